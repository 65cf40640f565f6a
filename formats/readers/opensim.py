"""Writers of a gaze/mocap trial for other tools: OpenSim TRC (markers), MOT (forces), CSV streams.

``.trc``
    OpenSim/SIMM marker file (``PathFileType 4``, tab separated): markers
    in millimetres at their own rate, ``Frame#`` 1-based from the clock's
    ``first_frame``; a missing sample is an empty field (OpenSim reads it as
    NaN).
``.mot``
    OpenSim external-loads file: per force platform ``k`` (1-based),
    ``k_ground_force_v{x,y,z}`` (N), ``k_ground_force_p{x,y,z}`` (centre of
    pressure, m) and ``k_ground_torque_{x,y,z}`` (free moment about the
    vertical, N m; the other two components 0), on the analog clock; NaN
    (unloaded) centre of pressure written as 0 with zero force, as OpenSim
    expects.
``.streams.csv``
    one CSV per stream clock beside the named path
    (``<stem>.mocap.csv``, ``<stem>.eye.csv``, ...): a ``time_s`` column and
    every 1-D variable of that stream; ``(time, marker, space)`` positions as
    ``<marker>_x``/``_y``/``_z``.

All three write the single gaze trial of the input (or ``group=``),
atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register

if TYPE_CHECKING:
    import xarray as xr


def _trial(path: Path, datasets: Any, group: str | None, need: str | None) -> xr.Dataset:
    """The one dataset holding ``need`` (``None``: any dataset with a ``time_*`` clock)."""

    def has(d: Any) -> bool:
        return need in d.variables if need else any(str(x).startswith("time_") for x in d.dims)

    candidates = {g: d for g, d in datasets.items() if has(d)}
    if group is not None:
        key = "/" + group.strip("/")
        if key not in candidates:
            raise FormatError(f"{path}: no dataset {key!r} with {need or 'a stream clock'!r}")
        ds = candidates[key]
    elif len(candidates) == 1:
        ds = next(iter(candidates.values()))
    else:
        raise FormatError(
            f"{path}: expected one trial with {need or 'a stream clock'!r}, "
            f"found {len(candidates)} "
            f"({', '.join(candidates) or 'none'}); choose one with group=..."
        )
    return ds.load() if hasattr(ds, "load") else ds


def _num(v: float) -> str:
    return "" if not np.isfinite(v) else f"{v:.6f}"


def trc_text(ds: Any, name: str) -> str:
    """The TRC text of a trial's markers (mm)."""
    t = np.asarray(ds["time_mocap"].values, float)
    rate = float(ds["time_mocap"].attrs.get("rate_hz", 1.0 / np.median(np.diff(t))))
    first = int(ds["time_mocap"].attrs.get("first_frame", 1))
    labels = [str(m) for m in ds["marker"].values]
    pos = np.asarray(ds["marker_position"].values, float) * 1000.0
    n = t.size
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{rate:.6g}\t{rate:.6g}\t{n}\t{len(labels)}\tmm\t{rate:.6g}\t{first}\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{lab}\t\t" for lab in labels).rstrip("\t"),
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(len(labels))),
        "",
    ]
    for i in range(n):
        vals = "\t".join(_num(v) for v in pos[i].ravel())
        lines.append(f"{first + i}\t{t[i]:.6f}\t{vals}")
    return "\n".join(lines) + "\n"


def mot_text(ds: Any, name: str) -> str:
    """The OpenSim external-loads (MOT) text of a trial's force platforms."""
    t = np.asarray(ds["time_analog"].values, float)
    force = np.asarray(ds["platform_force"].values, float)
    cop = np.asarray(ds["platform_cop"].values, float)
    free = np.asarray(ds["platform_free_moment"].values, float)
    n_pl = force.shape[1]
    cols = ["time"]
    for k in range(1, n_pl + 1):
        cols += [f"{k}_ground_force_v{a}" for a in "xyz"]
        cols += [f"{k}_ground_force_p{a}" for a in "xyz"]
        cols += [f"{k}_ground_torque_{a}" for a in "xyz"]
    unloaded = ~np.all(np.isfinite(cop), axis=2)  # (time, platform)
    force = np.where(unloaded[..., None], 0.0, np.nan_to_num(force))
    cop = np.where(unloaded[..., None], 0.0, cop)
    torque = np.zeros_like(free)
    torque[..., 2] = np.where(unloaded, 0.0, np.nan_to_num(free[..., 2]))
    table = [t[:, None]]
    for k in range(n_pl):
        table += [force[:, k], cop[:, k], torque[:, k]]
    data = np.concatenate(table, axis=1)
    head = [
        name,
        "version=1",
        f"nRows={data.shape[0]}",
        f"nColumns={data.shape[1]}",
        "inDegrees=yes",
        "endheader",
        "\t".join(cols),
    ]
    body = ["\t".join(f"{v:.6f}" for v in row) for row in data]
    return "\n".join(head + body) + "\n"


def _write_text(path: Path, text: str, overwrite: bool) -> None:
    from ..store import atomic_file

    with atomic_file(path, overwrite=overwrite) as tmp:
        tmp.write_text(text)


def write_trc(path: Path, datasets: Any, *, overwrite: bool = False, group: str | None = None):
    """Registry writer: the trial's markers as an OpenSim TRC file."""
    ds = _trial(path, datasets, group, "marker_position")
    if ds.sizes.get("marker", 0) == 0:
        raise FormatError(f"{path}: the trial has no markers to write as TRC")
    _write_text(path, trc_text(ds, path.name), overwrite)


def write_mot(path: Path, datasets: Any, *, overwrite: bool = False, group: str | None = None):
    """Registry writer: the trial's force platforms as an OpenSim external-loads MOT file."""
    ds = _trial(path, datasets, group, "platform_force")
    _write_text(path, mot_text(ds, path.name), overwrite)


def stream_tables(ds: Any) -> dict[str, tuple[list[str], np.ndarray]]:
    """``{stream: (columns, (time, column) array)}`` of every stream clock of a trial."""
    out = {}
    for dim in ds.dims:
        dim = str(dim)
        if not dim.startswith("time_"):
            continue
        cols, data = ["time_s"], [np.asarray(ds[dim].values, float)]
        for name, var in ds.data_vars.items():
            if not var.dims or var.dims[0] != dim or var.dtype.kind not in "fiub":
                continue
            values = np.asarray(var.values, float)
            if var.ndim == 1:
                cols.append(str(name))
                data.append(values)
            elif var.dims == (dim, "marker", "space"):
                for j, m in enumerate(ds["marker"].values):
                    for a, axis in enumerate("xyz"):
                        cols.append(f"{m}_{axis}")
                        data.append(values[:, j, a])
            elif var.ndim == 2 and var.dims[1] == "space":
                for a, axis in enumerate("xyz"):
                    cols.append(f"{name}_{axis}")
                    data.append(values[:, a])
        out[dim[5:]] = (cols, np.stack(data, axis=1))
    return out


def write_stream_csv(
    path: Path, datasets: Any, *, overwrite: bool = False, group: str | None = None
):
    """Registry writer: one CSV per stream, ``<stem>.<stream>.csv`` beside ``path``."""
    import io

    ds = _trial(path, datasets, group, None)
    stem = path.name[: -len(".streams.csv")] if path.name.endswith(".streams.csv") else path.stem
    for stream, (cols, data) in stream_tables(ds).items():
        buf = io.StringIO()
        buf.write(",".join(cols) + "\n")
        np.savetxt(buf, data, delimiter=",", fmt="%.9g")
        _write_text(path.with_name(f"{stem}.{stream}.csv"), buf.getvalue(), overwrite)


for _fmt in (
    FileFormat(
        name="opensim_trc",
        description="OpenSim TRC markers (mm) of a motion-capture trial (write only)",
        extensions=(".trc",),
        write=write_trc,
        options=("group",),
    ),
    FileFormat(
        name="opensim_mot",
        description="OpenSim external loads (MOT) of a trial's force platforms (write only)",
        extensions=(".mot",),
        write=write_mot,
        options=("group",),
    ),
    FileFormat(
        name="stream_csv",
        description="one CSV per stream of a gaze trial: NAME.streams.csv -> NAME.<stream>.csv",
        write=write_stream_csv,
        options=("group",),
    ),
):
    register(_fmt)

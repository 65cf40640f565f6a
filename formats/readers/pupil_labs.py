"""Pupil Labs exports: Core ``gaze_positions.csv``, Invisible/Neon ``gaze.csv`` and ``imu.csv``.

Streams produced (each on its own clock, never resampled):

``eye`` (``time_eye``)
    ``eye_pitch`` (rad, positive looking *down*: minus Pupil's elevation),
    ``eye_yaw`` (rad, Pupil's azimuth, positive to the right), ``gaze_x``,
    ``gaze_y`` (scene-camera pixels; Core: normalised 0-1), ``worn``,
    ``fixation_id``, ``blink_id`` (NaN outside fixations / blinks),
    Core only: ``confidence`` (samples below ``min_confidence`` get NaN angles),
    per eye ``eye0_center``/``eye1_center`` (m), ``eye0_gaze_normal``/...,
    ``eye_pitch_eye0``/``eye_pitch_eye1`` and ``gaze_eyes`` (1, 2: one eye;
    3: binocular sample).
``imu`` (``time_imu``), read from the ``imu.csv`` beside a ``gaze.csv``
    ``imu_pitch``, ``imu_roll``, ``imu_yaw`` (rad, Pupil's Euler angles,
    unchanged sign: Pupil reports pitch positive with the head tilted *up*,
    so head pitch looking down is ``-imu_pitch``; see
    :func:`sims.gaze.signals.head_pitch_from_imu`), ``imu_gyro`` (rad/s) and
    ``imu_acceleration`` (m/s^2) as ``(time_imu, space)``.
Blinks from ``blinks.csv`` become ``event`` entries labelled ``blink``.

Clock: Invisible/Neon time stamps are Unix nanoseconds; one origin, the
earliest first time stamp of the files read together, is subtracted from all
of them (kept on each clock as ``time_origin``, the integer, with
``time_origin_units`` ``"ns"``), so ``eye`` and ``imu`` stay aligned. Core
time stamps (Pupil time, seconds) start at 0 at the first sample.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common

if TYPE_CHECKING:
    import xarray as xr

NEON_TIME = "timestamp [ns]"
CORE_TIME = "gaze_timestamp"
G = 9.80665
DEG = np.pi / 180.0


def _sibling(path: Path, word: str) -> Path | None:
    """``imu.csv`` beside ``gaze.csv`` (or ``x_imu.csv`` beside ``x_gaze.csv``)."""
    name = path.name
    idx = name.lower().rfind("gaze")
    if idx < 0:
        return None
    candidate = path.with_name(name[:idx] + word + name[idx + 4 :])
    return candidate if candidate.exists() and candidate != path else None


def _read_neon_gaze(path: Path, origin: int) -> tuple[np.ndarray, dict[str, Any]]:
    names, cols = common.read_table(path)
    common.require_columns(path, names, [NEON_TIME, "azimuth [deg]", "elevation [deg]"])
    ns = common.integer_column(path, NEON_TIME, cols[NEON_TIME])
    t = (ns - origin) * 1e-9
    elevation = common.numeric(path, "elevation [deg]", cols["elevation [deg]"])
    azimuth = common.numeric(path, "azimuth [deg]", cols["azimuth [deg]"])
    variables: dict[str, Any] = {
        "eye_pitch": -elevation * DEG,
        "eye_yaw": (("time_eye",), azimuth * DEG, {"units": "rad", "long_name": "eye azimuth"}),
    }
    for col, name, units in (
        ("gaze x [px]", "gaze_x", "pixel"),
        ("gaze y [px]", "gaze_y", "pixel"),
        ("worn", "worn", None),
        ("fixation id", "fixation_id", None),
        ("blink id", "blink_id", None),
    ):
        if col in cols:
            attrs = {"units": units} if units else {}
            variables[name] = (("time_eye",), common.numeric(path, col, cols[col]), attrs)
    return t, variables


def _read_neon_imu(path: Path, origin: int) -> tuple[np.ndarray, dict[str, Any]]:
    names, cols = common.read_table(path)
    common.require_columns(path, names, [NEON_TIME, "pitch [deg]", "roll [deg]"])
    ns = common.integer_column(path, NEON_TIME, cols[NEON_TIME])
    t = (ns - origin) * 1e-9
    variables: dict[str, Any] = {}
    for col, name in (
        ("pitch [deg]", "imu_pitch"),
        ("roll [deg]", "imu_roll"),
        ("yaw [deg]", "imu_yaw"),
    ):
        if col in cols:
            variables[name] = (
                ("time_imu",),
                common.numeric(path, col, cols[col]) * DEG,
                {"units": "rad", "convention": "Pupil Labs IMU Euler angle, pitch positive up"},
            )
    for prefix, name, scale, units in (
        ("gyro", "imu_gyro", DEG, "rad s-1"),
        ("acceleration", "imu_acceleration", G, "m s-2"),
    ):
        axes = [c for c in names if c.startswith(prefix + " ")]
        if len(axes) == 3:
            data = np.stack([common.numeric(path, c, cols[c]) for c in sorted(axes)], axis=1)
            variables[name] = (("time_imu", "space"), data * scale, {"units": units})
    return t, variables


def _read_blinks(path: Path, origin: int) -> dict[str, Any]:
    names, cols = common.read_table(path)
    common.require_columns(path, names, ["start timestamp [ns]", "end timestamp [ns]"])
    start = common.integer_column(path, "start timestamp [ns]", cols["start timestamp [ns]"])
    end = common.integer_column(path, "end timestamp [ns]", cols["end timestamp [ns]"])
    n = start.size
    return common.event_variables(
        (start - origin) * 1e-9,
        ["blink"] * n,
        ["eye"] * n,
        (end - start) * 1e-9,
        [path.name] * n,
    )


def _first_ns(path: Path, column: str) -> int:
    lines = common.head_lines(path, 2) + ["", ""]
    header, first = lines[0].split(","), lines[1].split(",")
    if column not in header or len(first) != len(header):
        raise FormatError(f"{path}: missing required column {column!r} or no data rows")
    try:
        return int(first[header.index(column)])
    except ValueError:
        raise FormatError(
            f"{path}: column {column!r}: expected an integer, found {first!r}"
        ) from None


def read_neon(
    path: Path,
    *,
    imu: str | Path | bool | None = None,
    blinks: str | Path | bool | None = None,
    trial: str | None = None,
) -> xr.Dataset:
    """Read an Invisible/Neon ``gaze.csv`` (and its ``imu.csv``/``blinks.csv``) or an ``imu.csv``.

    Parameters
    ----------
    path
        ``gaze.csv`` or ``imu.csv`` of a Pupil Cloud / Neon export.
    imu, blinks
        Paths of the IMU and blink files; ``None`` finds them beside ``path``
        (the name with ``gaze`` replaced), ``False`` skips them.
    trial
        Trial name; default from the file name.

    Returns
    -------
    xarray.Dataset
        A ``gaze`` dataset with streams ``eye`` and/or ``imu``.
    """
    from ..schemas import gaze

    path = Path(path)
    header = (common.head_lines(path, 1) or [""])[0]
    is_imu = "pitch [deg]" in header and "elevation [deg]" not in header
    gaze_path = None if is_imu else path
    imu_path = path if is_imu else None
    if not is_imu:
        if imu is None:
            imu_path = _sibling(path, "imu")
        elif imu:
            imu_path = Path(imu)
        if blinks is None:
            blinks_path = _sibling(path, "blinks")
        else:
            blinks_path = Path(blinks) if blinks else None
    else:
        blinks_path = None
    used = [p for p in (gaze_path, imu_path) if p is not None]
    origin = min(_first_ns(p, NEON_TIME) for p in used)
    if blinks_path is not None:
        origin = min(origin, _first_ns(blinks_path, "start timestamp [ns]"))
    streams: dict[str, np.ndarray] = {}
    variables: dict[str, Any] = {}
    clocks: dict[str, dict] = {}
    for stream, p, fn in (("eye", gaze_path, _read_neon_gaze), ("imu", imu_path, _read_neon_imu)):
        if p is None:
            continue
        t, v = fn(p, origin)
        streams[stream] = t
        variables.update(v)
        info = common.clock_info(t, path=p, stream=stream)
        info.update(source_file=str(p), device="Pupil Labs Invisible/Neon")
        info.update(common.origin_attrs(origin, "ns"))
        clocks[stream] = info
    if blinks_path is not None:
        variables.update(_read_blinks(blinks_path, origin))
    sources = [str(p) for p in (gaze_path, imu_path, blinks_path) if p is not None]
    ds = gaze.from_numpy(
        streams,
        variables,
        trial=trial or common.trial_name(path, strip=("gaze", "imu")),
        source_file="; ".join(sources),
        device="Pupil Labs Invisible/Neon",
        reader="cgstore.formats.readers.pupil_labs",
    )
    return common.annotate_clocks(ds, clocks)


def read_core(path: Path, *, min_confidence: float = 0.6, trial: str | None = None) -> xr.Dataset:
    """Read a Pupil Core ``gaze_positions.csv`` export.

    Eye pitch comes from ``gaze_point_3d`` in scene-camera coordinates
    (x right, y down, z forward): ``atan2(y, hypot(x, z))``, positive down;
    yaw is ``atan2(x, z)``. Samples with ``confidence < min_confidence`` keep
    their time stamp and get NaN angles.
    """
    from ..schemas import gaze

    path = Path(path)
    names, cols = common.read_table(path)
    common.require_columns(
        path,
        names,
        [CORE_TIME, "confidence", "gaze_point_3d_x", "gaze_point_3d_y", "gaze_point_3d_z"],
    )
    t = common.numeric(path, CORE_TIME, cols[CORE_TIME])
    if t.size == 0:
        raise FormatError(f"{path}: no gaze samples")
    origin = t[0]
    t = t - origin
    conf = common.numeric(path, "confidence", cols["confidence"])
    x, y, z = (
        common.numeric(path, f"gaze_point_3d_{a}", cols[f"gaze_point_3d_{a}"]) for a in "xyz"
    )
    pitch = np.arctan2(y, np.hypot(x, z))
    yaw = np.arctan2(x, z)
    low = ~(conf >= float(min_confidence))
    pitch[low] = np.nan
    yaw[low] = np.nan
    variables: dict[str, Any] = {
        "eye_pitch": pitch,
        "eye_yaw": (("time_eye",), yaw, {"units": "rad"}),
        "confidence": (("time_eye",), conf, {}),
    }
    for col, name in (("norm_pos_x", "gaze_x"), ("norm_pos_y", "gaze_y")):
        if col in cols:
            variables[name] = (("time_eye",), common.numeric(path, col, cols[col]), {"units": "1"})
    variables.update(_core_per_eye(path, cols, low))
    info = common.clock_info(t, path=path, stream="eye")
    info.update(source_file=str(path), device="Pupil Labs Core", **common.origin_attrs(origin, "s"))
    ds = gaze.from_numpy(
        {"eye": t},
        variables,
        trial=trial or common.trial_name(path, strip=("gaze_positions",)),
        source_file=str(path),
        device="Pupil Labs Core",
        reader="cgstore.formats.readers.pupil_labs",
        min_confidence=float(min_confidence),
    )
    return common.annotate_clocks(ds, {"eye": info})


def _core_per_eye(path: Path, cols: dict[str, np.ndarray], low: np.ndarray) -> dict[str, Any]:
    """Pupil Core per-eye columns: eye centres, gaze normals, per-eye pitch, which eyes.

    ``eye{k}_center`` (m, scene camera), ``eye{k}_gaze_normal`` (unit vector),
    ``eye_pitch_eye{k}`` (rad, positive down, NaN below ``min_confidence``)
    for each eye ``k`` (0: right, 1: left in Pupil's numbering) with columns,
    and ``gaze_eyes`` per sample: 1 = eye 0 only, 2 = eye 1 only, 3 = both
    (binocular), 0 = unknown; from ``base_data`` (``"<t>-0 <t>-1"``) when
    present, else from which eyes have a gaze normal.
    """
    out: dict[str, Any] = {}
    seen = []
    for k in (0, 1):
        normal_cols = [f"gaze_normal{k}_{a}" for a in "xyz"]
        if not all(c in cols for c in normal_cols):
            continue
        normal = np.stack([common.numeric(path, c, cols[c]) for c in normal_cols], axis=1)
        out[f"eye{k}_gaze_normal"] = (("time_eye", "space"), normal, {"units": "1"})
        centre_cols = [f"eye_center{k}_3d_{a}" for a in "xyz"]
        if all(c in cols for c in centre_cols):
            centre = np.stack([common.numeric(path, c, cols[c]) for c in centre_cols], axis=1)
            out[f"eye{k}_center"] = (("time_eye", "space"), centre * 1e-3, {"units": "m"})
        pitch = np.arctan2(normal[:, 1], np.hypot(normal[:, 0], normal[:, 2]))
        pitch[low] = np.nan
        out[f"eye_pitch_eye{k}"] = (("time_eye",), pitch, {"units": "rad"})
        seen.append((k, np.all(np.isfinite(normal), axis=1)))
    eyes = np.zeros(len(low), dtype=np.int8)
    if "base_data" in cols:
        for i, text in enumerate(cols["base_data"]):
            ids = {tok.rsplit("-", 1)[-1] for tok in str(text).split() if "-" in tok}
            eyes[i] = (1 if "0" in ids else 0) + (2 if "1" in ids else 0)
    elif seen:
        for k, ok in seen:
            eyes += ok.astype(np.int8) * (1 << k)
    if "base_data" in cols or seen:
        out["gaze_eyes"] = (
            ("time_eye",),
            eyes,
            {"long_name": "eyes behind the sample: 1 eye0, 2 eye1, 3 both (binocular), 0 unknown"},
        )
    return out


def read_pupil_labs(path: Path, **options: Any) -> dict[str, Any]:
    """Registry entry: ``{"/gaze/<trial>": dataset}`` for any Pupil Labs export."""
    header = (common.head_lines(path, 1) or [""])[0]
    if CORE_TIME in header:
        ds = read_core(
            path, **{k: v for k, v in options.items() if k in ("min_confidence", "trial")}
        )
    elif NEON_TIME in header:
        ds = read_neon(
            path, **{k: v for k, v in options.items() if k in ("imu", "blinks", "trial")}
        )
    else:
        raise FormatError(
            f"{path}: not a Pupil Labs export: expected a {NEON_TIME!r} (Invisible/Neon) or "
            f"{CORE_TIME!r} (Core) column in the header, found {header.strip()[:200]!r}"
        )
    return {f"/gaze/{ds.attrs['trial']}": ds}


def _sniff(path: Path, head: bytes) -> bool:
    first = head.split(b"\n", 1)[0]
    return (
        b"timestamp [ns]" in first and (b"elevation [deg]" in first or b"pitch [deg]" in first)
    ) or (CORE_TIME.encode() in first)


FORMAT = register(
    FileFormat(
        name="pupil_labs",
        description="Pupil Labs export (Core gaze_positions.csv, Invisible/Neon gaze.csv, imu.csv)",
        extensions=(".csv",),
        read=read_pupil_labs,
        sniff=_sniff,
        priority=5,
        options=("imu", "blinks", "min_confidence", "trial"),
    )
)

"""C3D motion-capture files, through ``ezc3d`` with the pure-Python ``c3d`` package as fallback.

Reader and writer (``ezc3d``): a trial read here writes back to C3D with the
same markers, analog channels, events and first frame (see
:func:`c3d_from_dataset`).

``ezc3d`` is tried first; files it refuses (MIPS/SGI processor files, some
malformed parameter sections) are read with ``c3d``. Before either library
sees a file, its header is checked here: ``ezc3d`` hangs on a file truncated
inside the parameter section and silently returns fewer frames for one
truncated inside the data, so both are refused with a clear
:class:`~formats.errors.FormatError` instead.

What lands in the ``gaze`` trial
--------------------------------
``time_mocap``, ``marker``, ``marker_position`` (m, NaN where the marker is
missing), ``marker_residual`` (m, NaN where missing)
    Only real markers; model outputs listed in ``POINT:ANGLES``, ``FORCES``,
    ``MOMENTS``, ``POWERS`` (Plug-in Gait angles etc., not positions) are
    skipped and named in the ``skipped_points`` attribute.
``time_analog``, ``analog``, ``analog_value`` ``(time_analog, analog)``
    Analog channels at their own rate, scaled by the file's
    ``ANALOG:SCALE/OFFSET/GEN_SCALE``; ``analog_units`` per channel.
``platform``, ``platform_force``, ``platform_moment``, ``platform_cop``, ``platform_free_moment``
    Force platforms (``FORCE_PLATFORM`` group) as ezc3d computes them, per
    platform on the analog clock: force (N), moment at the platform origin
    (N m), centre of pressure (m, lab frame), free moment (N m);
    ``platform_corners`` (m). The raw channels stay in ``analog_value``.
``event_*``
    ``EVENT`` group (``LABELS``, ``CONTEXTS``, ``TIMES`` as minutes and
    seconds), or the header's event block when there is no such group.

Missing samples: ``ezc3d`` reports NaN with residual -1, ``c3d`` zeros with
residual -1; both become NaN here. Residuals follow the C3D specification
(low byte of the fourth word times ``|POINT:SCALE|``); ``ezc3d`` 1.7 reports
the *high* byte (the camera mask) as the residual and the low byte as
``camera_masks``, so on that path the residual is rebuilt from its camera
masks (bits 0-6; the rare residual bytes >= 128 lose their top bit).

Time convention
---------------
``time_mocap`` is in seconds from the first frame *stored in the file*:
sample ``i`` is at ``i / POINT:RATE``. The C3D frame number of sample 0 is
kept, 1-based as in the C3D header, in the ``first_frame`` attribute of the
clock (ezc3d's header reports it 0-based, ``c3d`` 1-based; both are
normalised), and ``time_origin_s = (first_frame - 1) / rate`` is the capture
time of sample 0. Event times in a C3D file are capture times (frame ``n``
at ``(n - 1) / rate``); they are shifted onto the same clock, so an event at
frame ``first_frame + i`` has time ``i / rate``. Analog sample ``j`` is at
``j / ANALOG:RATE`` on ``time_analog`` (sample 0 coincides with point frame 0).

Eye-tracker streams
-------------------
``eye=PATH`` (or a list) reads eye-tracker files with their own registered
readers (``eye_format`` forces one) and merges their streams into the same
trial; ``eye_offset`` (s) is added to their clocks (the eye recording started
``eye_offset`` seconds after the first mocap frame), since a C3D file has no
absolute time to align them by.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common
from ._c3d_backends import C3DContent, C3DHeader, load_c3d, read_header

if TYPE_CHECKING:
    import ezc3d
    import xarray as xr

__all__ = ["C3DContent", "C3DHeader", "load_c3d", "read_header", "read_c3d_trial", "write_c3d"]

LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "dm": 0.1, "in": 0.0254}

# --------------------------------------------------------------------------- dataset


def read_c3d_trial(
    path: Path,
    *,
    backend: str = "auto",
    eye: Any = None,
    eye_format: str | None = None,
    eye_offset: float = 0.0,
    align_event: str | None = None,
    trial: str | None = None,
) -> xr.Dataset:
    """Read a C3D trial (and optional eye-tracker files) into one ``gaze`` dataset.

    Parameters
    ----------
    path
        C3D file.
    backend
        ``"auto"``, ``"ezc3d"`` or ``"c3d"``.
    eye
        Eye-tracker file(s) to merge into the trial (path, list, or comma-separated).
    eye_format
        Registered format name of the eye files (detected when ``None``).
    eye_offset
        Seconds added to the eye streams' clocks (their start on the mocap clock).
    align_event
        Event label present in the C3D file and the eye files: their clocks are
        shifted so that it coincides (instead of ``eye_offset``).
    trial
        Trial name (default: file stem).

    Returns
    -------
    xarray.Dataset
        A ``gaze`` dataset; see the module docstring for its content.

    Examples
    --------
    >>> from pathlib import Path
    >>> p = Path(__file__).resolve().parents[3] / "shared/data/mocap/Eb015pi.c3d"
    >>> ds = read_c3d_trial(p)
    >>> ds.sizes["marker"], ds.time_mocap.attrs["rate_hz"]
    (26, 50.0)
    """
    from ..schemas import gaze

    path = Path(path)
    content = load_c3d(path, backend=backend)
    notes = list(content.notes)
    if not content.units and content.points.shape[1] > 0:
        notes.append("the file has no POINT:UNITS parameter: positions are assumed in mm")
    content.units = content.units or "mm"
    for note in notes:
        warnings.warn(f"{path}: {note}", UserWarning, stacklevel=2)
    unit = content.units.lower()
    if unit not in LENGTH_UNITS:
        raise FormatError(
            f"{path}: POINT:UNITS is {content.units!r}; expected one of {', '.join(LENGTH_UNITS)}"
        )
    scale = LENGTH_UNITS[unit]
    skip = set(content.model_outputs)
    keep = [i for i, lab in enumerate(content.labels) if lab not in skip]
    labels, renamed = unique_labels([content.labels[i] for i in keep])
    if renamed:
        note = "duplicate marker labels renamed: " + ", ".join(
            f"{old} -> {new}" for old, new in renamed
        )
        notes.append(note)
        warnings.warn(f"{path}: {note}", UserWarning, stacklevel=2)
    n = content.points.shape[0]
    if content.rate <= 0:
        raise FormatError(f"{path}: POINT:RATE is {content.rate}, expected a positive rate")
    t = np.arange(n) / content.rate
    origin = (content.first_frame - 1) / content.rate
    variables: dict[str, Any] = {
        "marker": gaze.as_string_array(labels),
        "marker_position": (content.points[:, keep] * scale).astype(np.float32),
        "marker_residual": (
            ("time_mocap", "marker"),
            content.residuals[:, keep] * scale,
            {"units": "m", "long_name": "marker residual, NaN where missing"},
        ),
    }
    streams: dict[str, Any] = {"mocap": t}
    clocks = {
        "mocap": {
            "rate_hz": content.rate,
            "first_frame": int(content.first_frame),
            "time_origin_s": float(origin),
            "source_file": str(path),
            "device": "motion capture (C3D)",
            "n_gaps": 0,
            "max_gap_s": 0.0,
            "duration_s": float(t[-1]) if n else 0.0,
        }
    }
    if content.analog.size:
        ns = content.analog.shape[0]
        streams["analog"] = np.arange(ns) / content.analog_rate
        variables["analog"] = (("analog",), np.asarray(content.analog_labels, dtype=str), {})
        variables["analog_value"] = (
            ("time_analog", "analog"),
            content.analog,
            {"long_name": "analog channels, scaled (units in analog_units)"},
        )
        variables["analog_units"] = (("analog",), np.asarray(content.analog_units, dtype=str), {})
        variables.update(platform_variables(content))
        clocks["analog"] = {
            "rate_hz": content.analog_rate,
            "source_file": str(path),
            "device": "analog (C3D)",
            "duration_s": float(streams["analog"][-1]),
        }
    if content.event_times:
        k = len(content.event_times)
        variables.update(
            common.event_variables(
                np.asarray(content.event_times) - origin,
                content.event_labels,
                content.event_contexts,
                None,
                [path.name] * k,
            )
        )
    ds = gaze.from_numpy(
        streams,
        variables,
        trial=trial or common.trial_name(path),
        source_file=str(path),
        device="motion capture (C3D)",
        reader=f"cgstore.formats.readers.c3d ({content.backend})",
        skipped_points=sorted(skip & set(content.labels)),
        point_units_in_file=content.units,
        c3d_notes="; ".join(notes),
    )
    ds = common.annotate_clocks(ds, clocks)
    eye_paths = common.as_paths(eye)
    if not eye_paths:
        return ds
    return merge_eye(
        ds,
        eye_paths,
        eye_format=eye_format,
        eye_offset=float(eye_offset),
        path=path,
        align_event=align_event,
    )


def platform_variables(content: C3DContent) -> dict[str, Any]:
    """``platform_force``/``_moment``/``_cop``/``_free_moment`` (time_analog, platform, space)."""
    pl = content.platforms
    if not pl or pl["force"].shape[0] != content.analog.shape[0]:
        return {}
    n = pl["force"].shape[1]
    dims = ("time_analog", "platform", "space")
    out: dict[str, Any] = {
        "platform": (("platform",), np.asarray([f"platform_{k + 1}" for k in range(n)]), {}),
        "platform_corners": (
            ("platform", "corner", "space"),
            pl["corners"],
            {"units": "m", "long_name": "platform corners in the lab frame"},
        ),
    }
    for key, units, long in (
        ("force", "N", "ground reaction force on the platform"),
        ("moment", "N m", "moment at the platform origin"),
        ("cop", "m", "centre of pressure (NaN while unloaded)"),
        ("free_moment", "N m", "free moment about the vertical (Tz)"),
    ):
        out[f"platform_{key}"] = (
            dims,
            pl[key],
            {"units": units, "long_name": long, "computed_by": "ezc3d"},
        )
    return out


def unique_labels(labels: list[str]) -> tuple[list[str], list[tuple[str, str]]]:
    """Unique labels: a repeated ``RFOO`` becomes ``RFOO_2``, ``RFOO_3`` ...; empty: ``unlabelled``.

    Returns the labels and the ``(old, new)`` renamings (empty when none).

    Examples
    --------
    >>> unique_labels(["RFOO", "LFOO", "RFOO", ""])
    (['RFOO', 'LFOO', 'RFOO_2', 'unlabelled'], [('RFOO', 'RFOO_2'), ('', 'unlabelled')])
    """
    seen = set(labels)
    count: dict[str, int] = {}
    out, renamed = [], []
    for lab in labels:
        base = lab or "unlabelled"
        count[base] = count.get(base, 0) + 1
        if count[base] == 1 and lab:
            out.append(lab)
            continue
        k = count[base]
        new = base if k == 1 else f"{base}_{k}"
        while new in seen:
            k += 1
            new = f"{lab}_{k}"
        seen.add(new)
        out.append(new)
        renamed.append((lab, new))
    return out, renamed


def _event_time(ds: Any, label: str) -> float | None:
    """Time of the first event labelled ``label`` (case and spaces ignored), or None."""
    if "event_label" not in ds:
        return None
    want = label.strip().lower()
    for t, lab in zip(ds["event_time"].values, ds["event_label"].values, strict=True):
        if str(lab).strip().lower() == want:
            return float(t)
    return None


def _overlap_note(ds: Any, eds: Any, p: Path) -> str:
    """A note when an eye stream covers only part of the mocap trial (after alignment)."""
    if "time_mocap" not in ds.dims or ds.sizes["time_mocap"] < 2:
        return ""
    m0, m1 = float(ds["time_mocap"].values[0]), float(ds["time_mocap"].values[-1])
    notes = []
    for d in eds.dims:
        if str(d).startswith("time_") and eds.sizes[d] > 1:
            e0, e1 = float(eds[d].values[0]), float(eds[d].values[-1])
            both = max(0.0, min(m1, e1) - max(m0, e0))
            if both < 0.95 * (m1 - m0):
                notes.append(
                    f"{p.name} {d} overlaps the motion capture for {both:.2f} s of {m1 - m0:.2f} s"
                )
    return "; ".join(notes)


def merge_eye(
    ds: Any,
    eye_paths: list[Path],
    *,
    eye_format: str | None,
    eye_offset: float,
    path: Path,
    align_event: str | None = None,
) -> xr.Dataset:
    """Merge the streams of eye-tracker files into the trial ``ds`` (clocks shifted by offset).

    ``align_event``: an event label both the C3D file and each eye file hold
    (a trigger, ``TRIALID 1`` ...); the eye clocks are shifted so the two
    coincide (replacing ``eye_offset``). A stream that then covers less than
    95 % of the motion capture is noted and warned about.
    """
    from .. import registry

    parts = [ds]
    notes = []
    for p in eye_paths:
        if not p.exists():
            raise FormatError(f"{p}: no such eye-tracker file (given with eye=)")
        found = registry.read(p, eye_format)
        for eds in found.values():
            if eds.attrs.get("cgstore_kind") != "gaze":
                raise FormatError(
                    f"{p}: is not an eye-tracker recording (kind {eds.attrs.get('cgstore_kind')!r})"
                )
            if align_event:
                t_m, t_e = _event_time(ds, align_event), _event_time(eds, align_event)
                if t_m is None or t_e is None:
                    where = path if t_m is None else p
                    raise FormatError(
                        f"{where}: no event {align_event!r} to align the streams by "
                        "(option align_event); events must be in both files"
                    )
                eye_offset = t_m - t_e
            if eye_offset:
                eds = eds.copy()
                for d in list(eds.dims):
                    if str(d).startswith("time_"):
                        attrs = dict(eds[d].attrs, offset_s=eye_offset)
                        eds = eds.assign_coords({d: (d, eds[d].values + eye_offset, attrs)})
                if "event_time" in eds:
                    eds["event_time"] = eds["event_time"].copy(
                        data=eds["event_time"].values + eye_offset
                    )
            note = _overlap_note(ds, eds, p)
            if note:
                warnings.warn(f"{path}: {note}", UserWarning, stacklevel=3)
                notes.append(note)
            parts.append(eds)
    merged = common.merge_trials(parts, path=path, trial=ds.attrs.get("trial"))
    if notes:
        merged.attrs["stream_overlap"] = "; ".join(notes)
    return merged


def read_c3d(path: Path, **options: Any) -> dict[str, Any]:
    """Registry entry: ``{"/gaze/<trial>": dataset}``."""
    ds = read_c3d_trial(path, **options)
    return {f"/gaze/{ds.attrs['trial']}": ds}


def c3d_from_dataset(ds: Any) -> ezc3d.c3d:
    """An ``ezc3d.c3d`` object holding a trial's markers, analog channels and events.

    Positions are written in millimetres (float storage); NaN samples get
    residual -1, valid ones residual 0 (residual values are not written:
    ezc3d 1.7 would store them in the camera-mask byte, see the module
    docstring); the clock's ``first_frame`` (1-based) is kept; event times
    go back to capture times (``t + (first_frame - 1) / rate``).
    """
    import ezc3d

    for v in ("marker", "marker_position"):
        if v not in ds.variables:
            raise FormatError(
                f"cannot write C3D: the dataset has no {v!r} (a motion-capture trial)"
            )
    rate = float(ds["time_mocap"].attrs.get("rate_hz", 0.0))
    t = np.asarray(ds["time_mocap"].values, dtype=np.float64)
    if not rate > 0 and t.size > 1:
        rate = float(1.0 / np.median(np.diff(t)))
    if not rate > 0:
        raise FormatError("cannot write C3D: the mocap clock has no rate (rate_hz)")
    first = int(ds["time_mocap"].attrs.get("first_frame", 1))
    c = ezc3d.c3d()
    labels = tuple(str(m) for m in ds["marker"].values)
    pos = np.asarray(ds["marker_position"].values, dtype=np.float64) * 1000.0  # (f, m, 3)
    pts = np.ones((4, pos.shape[1], pos.shape[0]))
    pts[:3] = pos.transpose(2, 1, 0)
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([rate])
    c["parameters"]["POINT"]["LABELS"]["value"] = labels
    c["parameters"]["POINT"]["UNITS"]["value"] = ("mm",)
    c["data"]["points"] = pts
    missing = np.any(np.isnan(pts[:3]), axis=0)
    residuals = np.zeros((1, pts.shape[1], pts.shape[2]))
    residuals[0][missing] = -1.0
    c["data"]["meta_points"]["residuals"] = residuals
    if "analog_value" in ds:
        a_rate = float(ds["time_analog"].attrs.get("rate_hz", 0.0))
        c["parameters"]["ANALOG"]["RATE"]["value"] = np.array([a_rate])
        c["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(str(a) for a in ds["analog"].values)
        if "analog_units" in ds:
            units = tuple(str(u) for u in ds["analog_units"].values)
            c["parameters"]["ANALOG"]["UNITS"]["value"] = units
        c["data"]["analogs"] = np.asarray(ds["analog_value"].values, dtype=np.float64).T[None]
    if "event_time" in ds:
        origin = (first - 1) / rate
        ctx = ds["event_context"].values if "event_context" in ds else [""] * ds.sizes["event"]
        for tv, lab, cx in zip(ds["event_time"].values, ds["event_label"].values, ctx, strict=True):
            capture = float(tv) + origin
            minutes = math.floor(capture / 60.0)
            c.add_event([minutes, capture - 60.0 * minutes], str(cx), str(lab))
    c["header"]["points"]["first_frame"] = first - 1  # ezc3d's header is 0-based
    return c


def write_c3d(
    path: Path, datasets: Any, *, overwrite: bool = False, group: str | None = None
) -> None:
    """Registry writer: the (single, or ``group``) mocap trial as a C3D file, atomically."""
    from ..store import atomic_file

    candidates = {g: d for g, d in datasets.items() if "marker_position" in d.variables}
    if group is not None:
        key = "/" + group.strip("/")
        if key not in candidates:
            raise FormatError(f"{path}: no motion-capture dataset {key!r}")
        ds = candidates[key]
    elif len(candidates) == 1:
        ds = next(iter(candidates.values()))
    else:
        raise FormatError(
            f"{path}: a C3D file holds one trial; found {len(candidates)} datasets with "
            f"marker_position ({', '.join(candidates) or 'none'}); choose one with group=..."
        )
    c = c3d_from_dataset(ds.load() if hasattr(ds, "load") else ds)
    with atomic_file(path, overwrite=overwrite) as tmp:
        staged = tmp.with_name(tmp.name + ".c3d")  # ezc3d appends .c3d to other names
        try:
            c.write(str(staged))
            staged.replace(tmp)
        finally:
            staged.unlink(missing_ok=True)


def _sniff(path: Path, head: bytes) -> bool:
    return len(head) >= 512 and head[1] == 0x50 and head[0] >= 2


FORMAT = register(
    FileFormat(
        name="c3d",
        description="C3D motion capture (ezc3d, c3d fallback); eye=... merges eye-tracker files",
        extensions=(".c3d",),
        read=read_c3d,
        write=write_c3d,
        sniff=_sniff,
        priority=5,
        options=("backend", "eye", "eye_format", "eye_offset", "align_event", "trial", "group"),
    )
)

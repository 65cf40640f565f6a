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
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common

PROCESSORS = {84: "intel", 85: "dec", 86: "mips"}
LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "dm": 0.1, "in": 0.0254}
MODEL_OUTPUT_PARAMS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")


@dataclass
class C3DHeader:
    """What the 512-byte header and the parameter-section header say."""

    processor: str
    parameter_block: int
    parameter_blocks: int
    points: int
    analog_per_frame_total: int
    first_frame: int
    last_frame: int
    is_float: bool
    data_block: int


@dataclass
class C3DContent:
    """Library-independent content of a C3D file (positions in file units)."""

    backend: str
    rate: float
    first_frame: int  # 1-based
    labels: list[str]
    units: str
    points: np.ndarray  # (frames, points, 3), NaN where missing
    residuals: np.ndarray  # (frames, points), NaN where missing
    analog_rate: float
    analog_labels: list[str]
    analog_units: list[str]
    analog: np.ndarray  # (samples, channels)
    event_times: list[float] = field(default_factory=list)  # capture seconds
    event_labels: list[str] = field(default_factory=list)
    event_contexts: list[str] = field(default_factory=list)
    model_outputs: list[str] = field(default_factory=list)


def _sign_negative(raw: bytes, processor: str) -> bool:
    if processor == "intel":
        return bool(raw[3] & 0x80)
    if processor == "dec":
        return bool(raw[1] & 0x80)
    return bool(raw[0] & 0x80)


def read_header(path: Path) -> C3DHeader:
    """Check that ``path`` is a complete C3D file and return its header.

    Raises
    ------
    FormatError
        Not a C3D file, unknown processor, or truncated (the parameter section
        or the frames the header announces do not fit in the file).
    """
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(512)
        if len(head) < 512:
            raise FormatError(
                f"{path}: truncated or not a C3D file: {len(head)} bytes, a C3D header alone "
                "is 512 bytes"
            )
        if head[1] != 0x50:
            raise FormatError(
                f"{path}: not a C3D file: byte 2 is 0x{head[1]:02x}, expected 0x50 (the C3D key)"
            )
        pblock = head[0]
        if pblock < 2:
            raise FormatError(
                f"{path}: damaged C3D header: parameter block {pblock}, expected >= 2"
            )
        fh.seek((pblock - 1) * 512)
        phead = fh.read(4)
    if len(phead) < 4:
        raise FormatError(
            f"{path}: truncated C3D file: the parameter section (block {pblock}) is missing"
        )
    proc_code = phead[3]
    if proc_code not in PROCESSORS:
        raise FormatError(
            f"{path}: unknown C3D processor type {proc_code}, expected 84 (Intel), 85 (DEC) "
            "or 86 (MIPS/SGI)"
        )
    processor = PROCESSORS[proc_code]
    nblocks = phead[2]
    end = "<" if processor in ("intel", "dec") else ">"
    words = struct.unpack(end + "256H", head)
    hdr = C3DHeader(
        processor=processor,
        parameter_block=pblock,
        parameter_blocks=nblocks,
        points=words[1],
        analog_per_frame_total=words[2],
        first_frame=words[3],
        last_frame=words[4],
        is_float=_sign_negative(head[12:16], processor),
        data_block=words[8],
    )
    param_end = (pblock - 1 + nblocks) * 512
    if size < param_end:
        raise FormatError(
            f"{path}: truncated C3D file: the parameter section needs {param_end} bytes "
            f"({nblocks} blocks from block {pblock}), the file has {size}"
        )
    frames = hdr.last_frame - hdr.first_frame + 1
    if hdr.data_block >= 2 and frames > 0:
        word = 4 if hdr.is_float else 2
        need = (hdr.data_block - 1) * 512 + frames * (
            4 * hdr.points + hdr.analog_per_frame_total
        ) * word
        if size < need:
            per_frame = (4 * hdr.points + hdr.analog_per_frame_total) * word
            have = max(0, (size - (hdr.data_block - 1) * 512) // per_frame) if per_frame else 0
            raise FormatError(
                f"{path}: truncated C3D file: the header announces {frames} frames "
                f"({need} bytes), the file has {size} bytes ({have} complete frames)"
            )
    return hdr


# --------------------------------------------------------------------------- backends


def _clean_labels(values: Any) -> list[str]:
    return [str(v).strip() for v in values]


def _label_list(get: Any, group: str, name: str, used: int) -> list[str]:
    out: list[str] = []
    suffix = ""
    k = 1
    while len(out) < used:
        vals = get(group, name + suffix)
        if vals is None:
            break
        out.extend(_clean_labels(vals))
        k += 1
        suffix = str(k)
    if len(out) < used:
        out.extend(f"{group.lower()}_{i}" for i in range(len(out), used))
    return out[:used]


def _events_from_params(get: Any) -> tuple[list[float], list[str], list[str]]:
    used = get("EVENT", "USED")
    times = get("EVENT", "TIMES")
    if used is None or times is None:
        return [], [], []
    n = int(np.asarray(used).ravel()[0])
    if n == 0:
        return [], [], []
    arr = np.asarray(times, dtype=np.float64)
    # TIMES is (2, n) minutes/seconds; some files come back flattened as m0, s0, m1, s1 ...
    pairs = (arr.T if arr.ndim == 2 and arr.shape[0] == 2 else arr.reshape(-1, 2))[:n]
    labels = _clean_labels(get("EVENT", "LABELS") or [""] * n)[:n]
    contexts = _clean_labels(get("EVENT", "CONTEXTS") or [""] * n)[:n]
    return list(pairs[:, 0] * 60.0 + pairs[:, 1]), labels, contexts


def _model_outputs(get: Any) -> list[str]:
    out: list[str] = []
    for name in MODEL_OUTPUT_PARAMS:
        vals = get("POINT", name)
        if vals is not None:
            out.extend(v for v in _clean_labels(vals) if v)
    return out


def _load_ezc3d(path: Path) -> C3DContent:
    import ezc3d

    c = ezc3d.c3d(str(path))
    params = c["parameters"]

    def get(group: str, name: str) -> Any:
        try:
            value = params[group][name]["value"]
        except KeyError:
            return None
        return list(value) if isinstance(value, list | tuple) else np.asarray(value)

    header = c["header"]
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, points, frames)
    used = pts.shape[1]
    meta = c["data"]["meta_points"]
    masks = np.asarray(meta["camera_masks"], dtype=bool)  # (7, points, frames)
    scale = abs(float(np.asarray(get("POINT", "SCALE")).ravel()[0]))
    low_byte = np.tensordot(2 ** np.arange(masks.shape[0]), masks, axes=(0, 0))
    invalid = (np.asarray(meta["residuals"])[0] < 0) | np.any(np.isnan(pts[:3]), axis=0)
    residuals = (low_byte * scale).T.astype(np.float64)
    residuals[invalid.T] = np.nan
    points = pts[:3].transpose(2, 1, 0).copy()
    points[invalid.T] = np.nan
    rate = float(header["points"]["frame_rate"])
    analog = np.asarray(c["data"]["analogs"], dtype=np.float64)[0].T  # (samples, channels)
    n_analog = analog.shape[1]
    ev_t, ev_l, ev_c = _events_from_params(get)
    if not ev_t:
        hev = header.get("events", {})
        for t, lab in zip(hev.get("events_time", ()), hev.get("events_label", ()), strict=False):
            if str(lab).strip():
                ev_t.append(float(t))
                ev_l.append(str(lab).strip())
                ev_c.append("")
    units = get("POINT", "UNITS")
    aunits = get("ANALOG", "UNITS") or []
    return C3DContent(
        backend=f"ezc3d {getattr(ezc3d, '__version__', '')}".strip(),
        rate=rate,
        first_frame=int(header["points"]["first_frame"]) + 1,
        labels=_label_list(get, "POINT", "LABELS", used),
        units=_clean_labels(units)[0] if units else "mm",
        points=points,
        residuals=residuals,
        analog_rate=float(header["analogs"]["frame_rate"]) if n_analog else 0.0,
        analog_labels=_label_list(get, "ANALOG", "LABELS", n_analog),
        analog_units=(_clean_labels(aunits) + [""] * n_analog)[:n_analog],
        analog=analog,
        event_times=ev_t,
        event_labels=ev_l,
        event_contexts=ev_c,
        model_outputs=_model_outputs(get),
    )


def _load_c3d(path: Path) -> C3DContent:
    import warnings

    import c3d

    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(fh)

        def get(group: str, name: str) -> Any:
            param = reader.get(f"{group}:{name}")
            if param is None:
                return None
            if param.bytes_per_element == -1:
                arr = param.string_array
                return list(np.atleast_1d(arr).ravel())
            kind = {4: ("float_array", "float_value"), 2: ("int16_array", "int16_value")}.get(
                param.bytes_per_element, ("int8_array", "int8_value")
            )
            try:
                return np.asarray(getattr(param, kind[0])).ravel()
            except (AssertionError, ValueError):
                return np.atleast_1d(getattr(param, kind[1]))

        frames_p, frames_a = [], []
        for _, p, a in reader.read_frames(copy=True):
            frames_p.append(p)
            if reader.analog_used:
                frames_a.append(np.asarray(a, dtype=np.float64).reshape(reader.analog_used, -1))
        if not frames_p:
            raise FormatError(f"{path}: the C3D file holds no frames")
        p = np.stack(frames_p).astype(np.float64)  # (frames, points, 5)
        invalid = p[:, :, 3] < 0
        points = p[:, :, :3].copy()
        points[invalid] = np.nan
        residuals = p[:, :, 3].copy()
        residuals[invalid] = np.nan
        analog = np.concatenate(frames_a, axis=1).T if reader.analog_used else np.zeros((0, 0))
        n_analog = analog.shape[1]
        ev_t, ev_l, ev_c = _events_from_params(get)
        if not ev_t:
            for t, lab in reader.header.events:
                if str(lab).strip():
                    ev_t.append(float(t))
                    ev_l.append(str(lab).strip())
                    ev_c.append("")
        units = get("POINT", "UNITS")
        aunits = get("ANALOG", "UNITS") or []
        return C3DContent(
            backend=f"c3d {getattr(c3d, '__version__', '')}".strip(),
            rate=float(reader.point_rate),
            first_frame=int(reader.first_frame),
            labels=_label_list(get, "POINT", "LABELS", reader.point_used),
            units=_clean_labels(units)[0] if units else "mm",
            points=points,
            residuals=residuals,
            analog_rate=float(reader.analog_rate) if n_analog else 0.0,
            analog_labels=_label_list(get, "ANALOG", "LABELS", n_analog),
            analog_units=(_clean_labels(aunits) + [""] * n_analog)[:n_analog],
            analog=analog,
            event_times=ev_t,
            event_labels=ev_l,
            event_contexts=ev_c,
            model_outputs=_model_outputs(get),
        )


def load_c3d(path: Path, *, backend: str = "auto") -> C3DContent:
    """Read the content of a checked C3D file with ``ezc3d`` or the ``c3d`` fallback.

    Parameters
    ----------
    backend
        ``"auto"`` (ezc3d, then c3d for what ezc3d refuses), ``"ezc3d"`` or ``"c3d"``.
    """
    hdr = read_header(path)
    if backend not in ("auto", "ezc3d", "c3d"):
        raise FormatError(f"C3D backend {backend!r}: expected auto, ezc3d or c3d")
    errors = []
    if backend in ("auto", "ezc3d") and not (backend == "auto" and hdr.processor == "mips"):
        try:
            return _load_ezc3d(path)
        except ImportError:
            if backend == "ezc3d":
                raise FormatError(
                    "the ezc3d package is not installed (pip install ezc3d)"
                ) from None
        except (RuntimeError, OSError, ValueError, IndexError) as exc:
            if backend == "ezc3d":
                raise FormatError(f"{path}: ezc3d cannot read it ({exc})") from None
            errors.append(f"ezc3d: {exc}")
    try:
        return _load_c3d(path)
    except ImportError:
        raise FormatError(
            f"{path}: needs the c3d package for this file ({'; '.join(errors) or hdr.processor})"
        ) from None
    except FormatError:
        raise
    except Exception as exc:  # the pure-Python reader raises assorted exceptions
        errors.append(f"c3d: {type(exc).__name__}: {exc}")
        raise FormatError(f"{path}: cannot be read as C3D ({'; '.join(errors)})") from None


# --------------------------------------------------------------------------- dataset


def read_c3d_trial(
    path: Path,
    *,
    backend: str = "auto",
    eye: Any = None,
    eye_format: str | None = None,
    eye_offset: float = 0.0,
    trial: str | None = None,
) -> Any:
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
    unit = content.units.lower()
    if unit not in LENGTH_UNITS:
        raise FormatError(
            f"{path}: POINT:UNITS is {content.units!r}; expected one of {', '.join(LENGTH_UNITS)}"
        )
    scale = LENGTH_UNITS[unit]
    skip = set(content.model_outputs)
    keep = [i for i, lab in enumerate(content.labels) if lab not in skip]
    labels = [content.labels[i] for i in keep]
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
        reader=f"formats.readers.c3d ({content.backend})",
        skipped_points=sorted(skip & set(content.labels)),
        point_units_in_file=content.units,
    )
    ds = common.annotate_clocks(ds, clocks)
    eye_paths = common.as_paths(eye)
    if not eye_paths:
        return ds
    return merge_eye(ds, eye_paths, eye_format=eye_format, eye_offset=float(eye_offset), path=path)


def merge_eye(
    ds: Any, eye_paths: list[Path], *, eye_format: str | None, eye_offset: float, path: Path
) -> Any:
    """Merge the streams of eye-tracker files into the trial ``ds`` (clocks shifted by offset)."""
    from .. import registry

    parts = [ds]
    for p in eye_paths:
        if not p.exists():
            raise FormatError(f"{p}: no such eye-tracker file (given with eye=)")
        found = registry.read(p, eye_format)
        for eds in found.values():
            if eds.attrs.get("cgstore_kind") != "gaze":
                raise FormatError(
                    f"{p}: is not an eye-tracker recording (kind {eds.attrs.get('cgstore_kind')!r})"
                )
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
            parts.append(eds)
    return common.merge_trials(parts, path=path, trial=ds.attrs.get("trial"))


def read_c3d(path: Path, **options: Any) -> dict[str, Any]:
    """Registry entry: ``{"/gaze/<trial>": dataset}``."""
    ds = read_c3d_trial(path, **options)
    return {f"/gaze/{ds.attrs['trial']}": ds}


def c3d_from_dataset(ds: Any) -> Any:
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
        options=("backend", "eye", "eye_format", "eye_offset", "trial", "group"),
    )
)

"""Reading C3D files for :mod:`formats.readers.c3d`: header checks and the two libraries.

``read_header`` checks a file before any library sees it (``ezc3d`` hangs on
a parameter section cut short); ``load_c3d`` reads it with ``ezc3d`` or the
pure-Python ``c3d`` package into one library-independent
:class:`C3DContent` (NaN for missing samples, residuals per the C3D
specification, 1-based first frame, events as capture times).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError

PROCESSORS = {84: "intel", 85: "dec", 86: "mips"}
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

    backend: str  # "" units: the file has no POINT:UNITS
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
    notes: list[str] = field(default_factory=list)  # header/parameter disagreements reconciled
    # force platforms (ezc3d's computation): force (N), moment (N m), cop (m), free moment (N m)
    # each (samples, platform, 3) on the analog clock; corners (platform, 4, 3) m
    platforms: dict[str, np.ndarray] = field(default_factory=dict)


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
    check_data_fits(path, hdr, size)
    return hdr


def check_data_fits(path: Path, hdr: C3DHeader, size: int) -> None:
    """Refuse a file whose data section is shorter than the frames its header announces."""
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


_MOMENT_UNITS = {"nmm": 1e-3, "nm": 1.0, "n.mm": 1e-3, "n.m": 1.0}
_POSITION_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


def _platforms(c: Any) -> dict[str, np.ndarray]:
    """Force, moment, centre of pressure and free moment per platform from an ``ezc3d.c3d``."""
    plates = c["data"].get("platform", []) if "data" in c else []
    if not plates:
        return {}
    out: dict[str, list[np.ndarray]] = {"force": [], "moment": [], "cop": [], "free_moment": []}
    corners = []
    for p in plates:
        m = _MOMENT_UNITS.get(str(p["unit_moment"]).strip().lower(), 1e-3)
        x = _POSITION_UNITS.get(str(p["unit_position"]).strip().lower(), 1e-3)
        out["force"].append(np.asarray(p["force"], float).T)
        out["moment"].append(np.asarray(p["moment"], float).T * m)
        out["cop"].append(np.asarray(p["center_of_pressure"], float).T * x)
        out["free_moment"].append(np.asarray(p["Tz"], float).T * m)
        corners.append(np.asarray(p["corners"], float).T * x)
    result = {k: np.stack(v, axis=1) for k, v in out.items()}
    result["corners"] = np.stack(corners)
    return result


def platforms_ezc3d(path: Path) -> tuple[dict[str, np.ndarray], str]:
    """Force platforms of a checked file computed by ezc3d: ``(arrays, "")`` or ``({}, why)``."""
    try:
        import ezc3d

        return _platforms(ezc3d.c3d(str(path), extract_forceplat_data=True)), ""
    except ImportError:
        return {}, "force platforms not computed: ezc3d is not installed"
    except (RuntimeError, OSError, ValueError, IndexError, KeyError) as exc:
        return {}, f"force platforms not computed (ezc3d: {exc})"


def _load_ezc3d(path: Path) -> C3DContent:
    import ezc3d

    try:
        c = ezc3d.c3d(str(path), extract_forceplat_data=True)
        plates, plate_note = _platforms(c), ""
    except (RuntimeError, ValueError, IndexError, KeyError) as exc:
        c = ezc3d.c3d(str(path))  # FORCE_PLATFORM parameters ezc3d cannot use
        plates, plate_note = {}, f"force platforms not computed (ezc3d: {exc})"
    params = c["parameters"]

    def get(group: str, name: str) -> list[Any] | np.ndarray | None:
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
        units=_clean_labels(units)[0] if units else "",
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
        notes=[plate_note] if plate_note else [],
        platforms=plates,
    )


def _load_c3d(path: Path, raw: bytes | None = None) -> C3DContent:
    import contextlib
    import io
    import warnings

    import c3d

    source = contextlib.nullcontext(io.BytesIO(raw)) if raw is not None else open(path, "rb")
    with source as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(fh)

        def get(group: str, name: str) -> list[Any] | np.ndarray | None:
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
            units=_clean_labels(units)[0] if units else "",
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


def check_parameters(
    path: Path, hdr: C3DHeader, *, max_records: int = 20000, raw: bytes | None = None
) -> list[str]:
    """Walk the parameter section's records and list what is malformed (empty: fine).

    ``ezc3d`` 1.7 crashes the interpreter (segmentation fault) or loops
    forever on some damaged parameter sections; files with problems here
    are read with the pure-Python ``c3d`` package instead. Checked: every
    record's name, the chain of offsets staying inside the section, each
    parameter's type, dimensions and data fitting its record, and every
    parameter belonging to a declared group; with analog data,
    ``ANALOG:SCALE`` and ``ANALOG:OFFSET`` present (ezc3d crashes without).
    """
    start = (hdr.parameter_block - 1) * 512
    end = start + hdr.parameter_blocks * 512
    if raw is not None:
        sec = raw[start:end]
    else:
        with open(path, "rb") as fh:
            fh.seek(start)
            sec = fh.read(end - start)
    order = "<" if hdr.processor in ("intel", "dec") else ">"
    problems: list[str] = []
    groups: set[int] = set()
    group_names: dict[int, str] = {}
    params: list[tuple[str, int]] = []
    sizes: dict[tuple[int, str], int] = {}
    pos = 4
    for _ in range(max_records):
        if pos + 2 > len(sec):
            problems.append(f"the record chain runs past the section end (byte {start + pos})")
            break
        nlen, gid = struct.unpack_from("bb", sec, pos)
        if nlen == 0 or gid == 0:
            break
        n = abs(nlen)
        name = sec[pos + 2 : pos + 2 + n]
        if len(name) < n or not all(32 < c < 127 for c in name):
            problems.append(
                f"record at byte {start + pos}: name {name[:16]!r} is not printable ASCII"
            )
            break
        off_pos = pos + 2 + n
        if off_pos + 2 > len(sec):
            problems.append(f"record {name.decode()!r} is cut by the section end")
            break
        (offset,) = struct.unpack_from(order + "h", sec, off_pos)
        body_end = len(sec) if offset == 0 else off_pos + offset
        if offset != 0 and (offset < 2 or body_end > len(sec)):
            problems.append(f"record {name.decode()!r}: offset {offset} leaves the section")
            break
        body = sec[off_pos + 2 : body_end]
        label = name.decode()
        if gid < 0:
            groups.add(-gid)
            group_names[-gid] = label
            if not body or 1 + body[0] > len(body):
                problems.append(f"group {label!r}: description longer than its record")
        else:
            params.append((label, gid))
            if len(body) < 2:
                problems.append(f"parameter {label!r}: record too short")
            else:
                typ, ndim = struct.unpack_from("bB", body, 0)
                dims = list(body[2 : 2 + ndim])
                sizes[(gid, label)] = int(np.prod(dims)) if dims else 1
                size = abs(typ) * int(np.prod(dims)) if dims else abs(typ)
                if typ not in (-1, 1, 2, 4):
                    problems.append(f"parameter {label!r}: unknown data type {typ}")
                elif ndim > 7 or 2 + ndim + size + 1 > len(body):
                    problems.append(
                        f"parameter {label!r}: {ndim} dimensions {dims} do not fit its record"
                    )
                elif offset != 0 and 2 + ndim + size + 1 + body[2 + ndim + size] > len(body):
                    problems.append(f"parameter {label!r}: description longer than its record")
        if offset == 0:
            break
        pos = body_end
    else:
        problems.append(f"more than {max_records} parameter records")
    orphans = sorted({label for label, gid in params if gid not in groups})
    if orphans:
        problems.append(f"parameters without a group: {', '.join(orphans[:5])}")
    analog = [g for g, n in group_names.items() if n == "ANALOG"]
    if hdr.analog_per_frame_total > 0 and analog:
        have = {label for label, gid in params if gid == analog[0]}
        missing = [n for n in ("SCALE", "OFFSET") if n not in have]
        if missing:  # ezc3d 1.7 crashes (SIGSEGV) scaling analog data without them
            problems.append(f"ANALOG:{' and ANALOG:'.join(missing)} missing")
        empty = [n for n in ("SCALE", "OFFSET") if sizes.get((analog[0], n)) == 0]
        if empty:  # ... and with them present but empty (py-c3d writes analog-only files so)
            problems.append(f"ANALOG:{' and ANALOG:'.join(empty)} empty")
    return problems


def load_c3d(path: Path, *, backend: str = "auto") -> C3DContent:
    """Read the content of a checked C3D file with ``ezc3d`` or the ``c3d`` fallback.

    Parameters
    ----------
    backend
        ``"auto"`` (ezc3d, then c3d for what ezc3d refuses: MIPS files,
        malformed parameter sections, ezc3d errors), ``"ezc3d"`` or ``"c3d"``.
    """
    from dataclasses import replace

    from ._c3d_reconcile import reconcile

    hdr = read_header(path)
    if backend not in ("auto", "ezc3d", "c3d"):
        raise FormatError(f"C3D backend {backend!r}: expected auto, ezc3d or c3d")
    rec = reconcile(path, hdr)
    if rec.data is not None:
        hdr = replace(hdr, data_block=rec.data_block, parameter_blocks=rec.parameter_blocks)
        check_data_fits(path, hdr, len(rec.data))
    content = _load_checked(path, hdr, backend, rec.data)
    if not content.platforms and content.backend.startswith("c3d") and hdr.processor != "mips":
        # analog-only files are read with the c3d package; ezc3d still computes the plates
        # when the parameter section is one it handles (checked: it never sees the others)
        if not check_parameters(path, hdr, raw=rec.data) and rec.data is None:
            content.platforms, why = platforms_ezc3d(path)
            if why:
                content.notes.append(why)
    content.notes = rec.notes + content.notes
    return content


def _load_checked(path: Path, hdr: C3DHeader, backend: str, raw: bytes | None) -> C3DContent:
    """``load_c3d`` after the header checks: pick the library, fall back, name what failed."""
    errors = []
    damaged = check_parameters(path, hdr, raw=raw)
    if damaged and backend == "ezc3d":
        raise FormatError(
            f"{path}: malformed C3D parameter section ({'; '.join(damaged[:3])}); ezc3d would "
            "crash on it, read it with backend='c3d' (or 'auto')"
        )
    if damaged:
        errors.append(f"parameter section: {'; '.join(damaged[:3])}")
    # ezc3d refuses MIPS files and reports no rate for files without points (analog only)
    use_ezc3d = not damaged and not (
        backend == "auto" and (hdr.processor == "mips" or hdr.points == 0)
    )
    if backend in ("auto", "ezc3d") and use_ezc3d:
        try:
            if raw is None:
                return _load_ezc3d(path)
            import tempfile

            with tempfile.TemporaryDirectory(prefix="cgstore-c3d-") as tmp:
                staged = Path(tmp) / "reconciled.c3d"  # ezc3d reads from a path only
                staged.write_bytes(raw)
                return _load_ezc3d(staged)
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
        return _load_c3d(path, raw)
    except ImportError:
        raise FormatError(
            f"{path}: needs the c3d package for this file ({'; '.join(errors) or hdr.processor})"
        ) from None
    except FormatError:
        raise
    except Exception as exc:  # the pure-Python reader raises assorted exceptions
        errors.append(f"c3d: {type(exc).__name__}: {exc}")
        raise FormatError(f"{path}: cannot be read as C3D ({'; '.join(errors)})") from None

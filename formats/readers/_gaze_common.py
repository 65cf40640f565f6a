"""Helpers shared by the gaze-trial readers (C3D, BVH, eye trackers).

Everything here is private to :mod:`formats.readers`: reading delimited text
tables (UTF-8 BOM, gzip, comma/tab/semicolon), turning columns into numbers
with errors that name the file, column and row, unit conversions to seconds
and radians, checking a stream's clock, and assembling or merging ``gaze``
datasets through the schema's :func:`formats.schemas.gaze.from_numpy` funnel.

Stream clocks
-------------
Every stream keeps its own clock ``time_<stream>`` in seconds. Readers of
eye trackers with absolute time stamps (Pupil Labs nanoseconds, EyeLink
milliseconds) subtract one origin shared by all streams of the same
recording, so that streams stay aligned; the origin is kept in the clock's
``time_origin`` attribute (a plain number in the source unit, exact: an
integer where the file's stamps are integers) with ``time_origin_units``.
Each clock also carries ``rate_hz`` (nominal rate: declared by the file, or
1 / median interval), ``n_gaps`` and ``max_gap_s`` (intervals
longer than 1.5 nominal periods), ``source_file`` and ``device``.
"""

from __future__ import annotations

import csv
import gzip
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError

if TYPE_CHECKING:
    import xarray as xr

#: Seconds per unit of a time column.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: Radians per unit of an angle column.
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
#: An interval longer than this many nominal periods counts as a gap.
GAP_FACTOR = 1.5


# --------------------------------------------------------------------------- text tables


def decode_text(raw: bytes) -> str:
    """UTF-8 text (BOM removed); a file that is not valid UTF-8 is read as Latin-1.

    Every byte sequence decodes (Latin-1 maps each byte to one character), so a
    stray non-UTF-8 byte in an export (a degree sign written by a Windows tool)
    never stops a reader; the numbers around it are unaffected.
    """
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def open_text(path: Path) -> str:
    """The whole text of ``path`` (gzip when it starts with the gzip magic), BOM removed."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({exc.strerror})") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise FormatError(f"{path}: damaged gzip data ({exc})") from None
    return decode_text(raw)


def head_lines(path: Path, n: int = 2, *, max_bytes: int = 1 << 16) -> list[str]:
    """The first ``n`` lines of a text file (any line ending, BOM removed), without reading it all.

    Lines end at ``\\n``, ``\\r\\n`` or a lone ``\\r`` (universal newlines); fewer
    than ``n`` are returned when the file is shorter.
    """
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes)
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({exc.strerror})") from None
    if raw[:2] == b"\x1f\x8b":
        return open_text(path).splitlines()[:n]
    if len(raw) == max_bytes and b"\n" in raw:  # do not cut a multi-byte character in two
        raw = raw[: raw.rfind(b"\n") + 1]
    return decode_text(raw).splitlines()[:n]


def read_table(
    path: Path,
    *,
    delimiter: str | None = None,
    header: bool = True,
    names: Sequence[str] | None = None,
) -> tuple[list[str], dict[str, np.ndarray]]:
    """Read a delimited table into string columns.

    Parameters
    ----------
    path
        CSV/TSV file, optionally gzip-compressed; a UTF-8 BOM is ignored.
    delimiter
        Field separator; guessed from the first line (tab, comma, semicolon)
        when ``None``.
    header
        Whether the first line holds the column names.
    names
        Column names for a headerless table (BIDS physio files).

    Returns
    -------
    names, columns
        Column names in file order and ``name -> array of str`` (one entry per row).
    """
    text = open_text(path)
    lines = text.splitlines()
    if not lines or not any(line.strip() for line in lines):
        raise FormatError(f"{path}: the file is empty, expected a table")
    if delimiter is None:
        first = lines[0]
        delimiter = max(("\t", ",", ";"), key=first.count)
        if first.count(delimiter) == 0:
            delimiter = "," if names is None or len(names) > 1 else "\t"
    # newline=None: a lone CR ends a line as CR-LF and LF do (csv refuses a bare CR in a field)
    rows = list(csv.reader(io.StringIO(text, newline=None), delimiter=delimiter))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if header:
        cols = [c.strip() for c in rows[0]]
        body = rows[1:]
    else:
        if names is None:
            raise FormatError(f"{path}: a table without a header needs column names")
        cols = list(names)
        body = rows
    if len(set(cols)) != len(cols):
        dup = sorted({c for c in cols if cols.count(c) > 1})
        raise FormatError(f"{path}: duplicate column names {dup}")
    n = len(cols)
    for i, row in enumerate(body):
        if len(row) != n:
            line = i + (2 if header else 1)
            raise FormatError(
                f"{path}: line {line} has {len(row)} fields, expected {n} ({', '.join(cols)})"
            )
    if body:
        table = np.asarray(body, dtype=object)
        columns = {c: table[:, j].astype(str) for j, c in enumerate(cols)}
    else:
        columns = {c: np.asarray([], dtype=str) for c in cols}
    return cols, columns


def require_columns(path: Path, available: Iterable[str], wanted: Iterable[str]) -> None:
    """Raise a :class:`FormatError` naming every missing column and the ones present."""
    have = list(available)
    missing = [w for w in wanted if w not in have]
    if missing:
        raise FormatError(
            f"{path}: missing required column(s) {', '.join(map(repr, missing))}; "
            f"found: {', '.join(map(repr, have))}"
        )


def numeric(path: Path, name: str, values: np.ndarray, *, first_line: int = 2) -> np.ndarray:
    """A string column as float64; empty fields and ``nan``/``NA`` become NaN.

    Raises a :class:`FormatError` naming the column and line of the first
    field that is not a number.
    """
    arr = np.char.strip(np.asarray(values, dtype=str))
    missing = np.isin(np.char.lower(arr), ("", "nan", "na", "n/a", "none", "."))
    try:  # fast path: every field a number or a missing marker
        return np.where(missing, "nan", arr).astype(np.float64)
    except ValueError:
        pass
    out = np.full(len(values), np.nan)
    for i, v in enumerate(values):
        s = v.strip()
        if s == "" or s.lower() in ("nan", "na", "n/a", "none", "."):
            continue
        try:
            out[i] = float(s)
        except ValueError:
            raise FormatError(
                f"{path}: column {name!r}, line {i + first_line}: "
                f"expected a number, found {str(v)!r}"
            ) from None
    return out


def integer_column(path: Path, name: str, values: np.ndarray) -> np.ndarray:
    """A column of integers (e.g. nanosecond time stamps) as int64, exact."""
    try:
        return np.char.strip(np.asarray(values, dtype=str)).astype(np.int64)
    except ValueError:
        pass
    out = np.empty(len(values), dtype=np.int64)
    for i, v in enumerate(values):
        try:
            out[i] = int(v.strip())
        except ValueError:
            try:
                out[i] = int(float(v))
            except ValueError:
                raise FormatError(
                    f"{path}: column {name!r}, line {i + 2}: expected an integer, found {str(v)!r}"
                ) from None
    return out


# --------------------------------------------------------------------------- units and clocks


def time_scale(unit: str, *, where: str = "") -> float:
    """Seconds per ``unit`` (``s``, ``ms``, ``us``, ``ns``)."""
    try:
        return TIME_UNITS[str(unit).strip().lower()]
    except KeyError:
        raise FormatError(
            f"{where}unknown time unit {unit!r}; expected one of {', '.join(TIME_UNITS)}"
        ) from None


def angle_scale(unit: str, *, where: str = "") -> float:
    """Radians per ``unit`` (``rad`` or ``deg``)."""
    key = str(unit).strip().lower()
    key = {"degree": "deg", "degrees": "deg", "radian": "rad", "radians": "rad"}.get(key, key)
    try:
        return ANGLE_UNITS[key]
    except KeyError:
        raise FormatError(
            f"{where}unknown angle unit {unit!r}; expected one of {', '.join(ANGLE_UNITS)}"
        ) from None


def clock_info(t: np.ndarray, *, path: Path, stream: str, rate_hz: float | None = None) -> dict:
    """Check a stream clock and describe it.

    The clock must be finite and non-decreasing (an eye tracker may repeat a
    time stamp, never go back; repeats are counted and warned about). Returns
    the attributes every clock carries: ``rate_hz``, ``n_duplicate_times``,
    ``n_gaps``, ``max_gap_s``, ``duration_s``.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.size == 0:
        raise FormatError(f"{path}: stream {stream!r} has no samples")
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise FormatError(f"{path}: stream {stream!r}: time stamp {bad} is not a number")
    dt = np.diff(t)
    if np.any(dt < 0):
        bad = int(np.flatnonzero(dt < 0)[0])
        raise FormatError(
            f"{path}: stream {stream!r}: time goes backwards at sample {bad + 1} "
            f"({t[bad]:.6f} s -> {t[bad + 1]:.6f} s); expected non-decreasing time stamps"
        )
    repeated = int(np.sum(dt == 0))
    if repeated:
        import warnings

        first = float(t[int(np.flatnonzero(dt == 0)[0])])
        warnings.warn(
            f"{path}: stream {stream!r}: {repeated} repeated time stamps (first at {first:.6f} s); "
            "kept as recorded and counted in the clock's n_duplicate_times (a time index that "
            "xarray can select or interpolate on needs them removed first)",
            UserWarning,
            stacklevel=3,
        )
    positive = dt[dt > 0]
    if rate_hz is None:
        rate_hz = float(1.0 / np.median(positive)) if positive.size else float("nan")
    period = 1.0 / rate_hz if rate_hz and np.isfinite(rate_hz) and rate_hz > 0 else np.nan
    gaps = dt[dt > GAP_FACTOR * period] if np.isfinite(period) else dt[:0]
    return {
        "rate_hz": float(rate_hz),
        "n_duplicate_times": repeated,
        "n_gaps": int(gaps.size),
        "max_gap_s": float(gaps.max()) if gaps.size else 0.0,
        "duration_s": float(t[-1] - t[0]),
    }


def origin_attrs(value: Any, unit: str) -> dict[str, Any]:
    """``time_origin`` as a plain number (int when integral, else float) and its unit.

    Examples
    --------
    >>> origin_attrs(np.float64(1216.218711), "s")
    {'time_origin': 1216.218711, 'time_origin_units': 's'}
    >>> origin_attrs(np.int64(1650316509598345895), "ns")["time_origin"]
    1650316509598345895
    """
    v = value.item() if hasattr(value, "item") else value
    if isinstance(v, float) and v.is_integer() and abs(v) < 2**53:
        v = int(v)
    return {"time_origin": v if isinstance(v, int) else float(v), "time_origin_units": str(unit)}


def trial_name(path: Path, strip: Sequence[str] = ()) -> str:
    """A group-friendly trial name from a file name (``suffixes`` and ``strip`` words removed)."""
    name = path.name
    for ext in (".gz", ".tsv", ".csv", ".txt", ".asc", ".c3d", ".bvh", ".json"):
        if name.lower().endswith(ext):
            name = name[: -len(ext)]
    for word in strip:
        for sep in ("_", "-", ""):
            if name.lower().endswith(sep + word) and len(name) > len(sep + word):
                name = name[: -len(sep + word)]
                break
    if name.lower() in strip or not name:
        name = path.parent.name or "trial"
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
    return safe or "trial"


def parse_mapping(value: Any, *, option: str) -> dict[str, str]:
    """A ``{key: value}`` option given as a dict or as ``"a=b,c=d"`` text (the CLI form)."""
    if value is None:
        return {}
    if isinstance(value, Mapping):
        return {str(k): str(v) for k, v in value.items()}
    out = {}
    for part in str(value).split(","):
        if not part.strip():
            continue
        if "=" not in part:
            raise FormatError(f"option {option}: expected key=value pairs, found {part!r}")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def as_paths(value: Any) -> list[Path]:
    """One path, a list of paths, or a comma-separated string of paths."""
    if value is None:
        return []
    if isinstance(value, str | Path):
        parts = [value] if isinstance(value, Path) else [p for p in value.split(",") if p]
        return [Path(p) for p in parts]
    return [Path(p) for p in value]


def screen_angles(
    x_px: np.ndarray,
    y_px: np.ndarray,
    *,
    resolution_px: Sequence[float],
    size_m: Sequence[float],
    distance_m: float,
    where: str = "",
) -> tuple[np.ndarray, np.ndarray]:
    """Gaze angles from on-screen pixel coordinates (origin top-left, y down).

    The eye is on the screen's normal through its centre at ``distance_m``.

    Returns
    -------
    yaw, pitch
        Radians; yaw positive to the right, pitch positive *down*.
    """
    res = np.asarray(resolution_px, dtype=np.float64).ravel()
    size = np.asarray(size_m, dtype=np.float64).ravel()
    if res.size != 2 or size.size != 2 or np.any(res <= 0) or np.any(size <= 0):
        raise FormatError(
            f"{where}screen geometry needs a resolution (w, h) in pixels and a size (w, h) in "
            f"metres, both positive; found {res.tolist()} and {size.tolist()}"
        )
    if not distance_m or distance_m <= 0:
        raise FormatError(f"{where}screen distance must be positive, found {distance_m!r} m")
    dx = (np.asarray(x_px, float) - res[0] / 2.0) * size[0] / res[0]
    dy = (np.asarray(y_px, float) - res[1] / 2.0) * size[1] / res[1]
    yaw = np.arctan2(dx, distance_m)
    pitch = np.arctan2(dy, np.hypot(distance_m, dx))
    return yaw, pitch


# --------------------------------------------------------------------------- datasets


def event_variables(
    times_s: Sequence[float],
    labels: Sequence[str],
    contexts: Sequence[str] | None = None,
    durations_s: Sequence[float] | None = None,
    sources: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Variables of the ``event`` dimension, sorted by time (empty dict when there are none)."""
    times = np.asarray(times_s, dtype=np.float64)
    if times.size == 0:
        return {}
    order = np.argsort(times, kind="stable")
    n = times.size
    contexts = list(contexts) if contexts is not None else [""] * n
    durations = np.asarray(durations_s if durations_s is not None else np.zeros(n), float)
    sources = list(sources) if sources is not None else [""] * n
    return {
        "event_time": (("event",), times[order], {"units": "s", "long_name": "event time"}),
        "event_label": (("event",), np.asarray(labels, dtype=str)[order], {}),
        "event_context": (("event",), np.asarray(contexts, dtype=str)[order], {}),
        "event_duration": (("event",), durations[order], {"units": "s"}),
        "event_source": (("event",), np.asarray(sources, dtype=str)[order], {}),
    }


def annotate_clocks(ds: Any, clocks: Mapping[str, Mapping[str, Any]]) -> xr.Dataset:
    """Attach clock attributes (``rate_hz``, gaps, source, device ...) to ``time_<stream>``."""
    for stream, attrs in clocks.items():
        dim = f"time_{stream}"
        for k, v in attrs.items():
            if v is not None:
                ds[dim].attrs[k] = v
    return ds


def funnel_variables(ds: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a gaze dataset into ``from_numpy`` arguments: streams and variables."""
    from ..schemas import gaze

    streams = {str(d)[len("time_") :]: ds[d].values for d in ds.dims if str(d).startswith("time_")}
    variables: dict[str, Any] = {}
    for name, var in ds.variables.items():
        name = str(name)
        if name in ds.dims and name.startswith("time_"):
            continue
        if gaze.SCHEMA.var(name) is not None:
            variables[name] = var
        else:
            variables[name] = (tuple(map(str, var.dims)), var.values, dict(var.attrs))
    return streams, variables


def _values(value: Any) -> np.ndarray:
    if isinstance(value, tuple):
        return np.asarray(value[1])
    return np.asarray(getattr(value, "values", value))


def merge_trials(datasets: Sequence[Any], *, path: Path, **attrs: Any) -> xr.Dataset:
    """Merge gaze datasets of one trial (e.g. motion capture + eye tracker) into one.

    Streams must have distinct clocks; ``event`` variables are concatenated
    and re-sorted by time; other variables must not collide. Dataset
    attributes ``source_file``, ``device`` and ``reader`` are joined with
    ``"; "``; ``attrs`` override.
    """
    from ..schemas import gaze

    streams: dict[str, Any] = {}
    variables: dict[str, Any] = {}
    clock_attrs: dict[str, dict] = {}
    events: list[dict[str, Any]] = []
    joined: dict[str, list[str]] = {"source_file": [], "device": [], "reader": []}
    other_attrs: dict[str, Any] = {}
    for ds in datasets:
        s, v = funnel_variables(ds)
        for name, stamps in s.items():
            if name in streams:
                raise FormatError(
                    f"{path}: two inputs both provide the stream {name!r} (time_{name}); "
                    "read them into separate trials or rename one stream"
                )
            streams[name] = stamps
            clock_attrs[name] = {
                k: val for k, val in ds[f"time_{name}"].attrs.items() if k not in ("units",)
            }
        ev = {k: v.pop(k) for k in list(v) if k.startswith("event_")}
        if ev:
            events.append(ev)
        for name, value in v.items():
            if name in variables and not np.array_equal(_values(value), _values(variables[name])):
                raise FormatError(f"{path}: two inputs both provide variable {name!r}")
            variables[name] = value
        for key in joined:
            val = ds.attrs.get(key)
            if val and str(val) not in joined[key]:
                joined[key].append(str(val))
        for key, val in ds.attrs.items():
            if key not in joined and not key.startswith("cgstore_"):
                other_attrs.setdefault(key, val)
    if events:
        names = sorted({k for e in events for k in e})
        cat: dict[str, list] = {k: [] for k in names}
        for e in events:
            n = len(next(iter(e.values()))[1])
            for k in names:
                if k in e:
                    cat[k].append(np.asarray(e[k][1]))
                else:
                    cat[k].append(np.zeros(n) if k == "event_duration" else np.full(n, "", str))
        times = np.concatenate(cat["event_time"])
        order = np.argsort(times, kind="stable")
        for k in names:
            first = next(e[k] for e in events if k in e)
            variables[k] = (("event",), np.concatenate(cat[k])[order], first[2])
    merged_attrs = dict(other_attrs)
    merged_attrs.update({k: "; ".join(v) for k, v in joined.items() if v})
    merged_attrs.update({k: v for k, v in attrs.items() if v is not None})
    ds = gaze.from_numpy(streams, variables, **merged_attrs)
    return annotate_clocks(ds, clock_attrs)

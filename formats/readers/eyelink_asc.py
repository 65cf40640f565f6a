"""SR Research EyeLink ``.asc`` files (edf2asc output): samples and events, as the manual defines.

The EyeLink user manual (ASC conversion chapter) defines the file:

- **Recording blocks.** Samples exist only between a ``START`` and its
  ``END`` line; everything else that starts with a number (calibration
  reports continue on lines of coefficients, ``  227.35 -1.5024 ...``) is
  not a sample. Each block declares its sample columns on its ``SAMPLES``
  line (eyes ``LEFT``/``RIGHT``; ``VEL`` velocity, ``RES`` resolution,
  ``INPUT`` the input port, ``HTARGET`` the target); ``START``'s eyes are
  used until it appears. A sample line starts in column 0 with its time
  stamp (milliseconds, digits with an optional fraction: ``.5`` at 2 kHz),
  then the declared columns (``.`` = missing, NaN here), then flag fields.
- **Events.** ``EFIX``, ``ESACC``, ``EBLINK`` become ``event`` entries
  labelled ``fixation``, ``saccade``, ``blink`` (context: the eye); their
  duration is the file's duration field, which is *inclusive* (first to
  last sample: ``EFIX L 1000 1132 133`` lasts 133 ms at 1 kHz). ``MSG``
  lines become events labelled with the text (context ``message``); an
  integer before the text is a time offset: the message's time is
  ``time - offset``. ``START``/``END`` become ``recording start``/``end``.

Variables: ``gaze_x``/``gaze_y`` (pixels), ``pupil_size`` (suffix
``_left``/``_right`` when binocular), and when declared ``gaze_vx``/
``gaze_vy`` (deg/s), ``resolution_x``/``resolution_y`` (pixel/deg),
``input``. Samples of all blocks share one clock; the gaps between blocks
are kept as they are (``n_gaps``, ``max_gap_s``).

Clock: ``time_eye`` in seconds from the first sample; ``time_origin`` is the
first sample's tracker time (a number, ``time_origin_units`` ``"ms"``).
Angles: with ``screen_distance_m`` and ``screen_size_m`` (w,h) options and
the file's ``DISPLAY_COORDS`` message, gaze pixels become ``eye_pitch``
(positive down) and ``eye_yaw``; without geometry only ``gaze_x``/``gaze_y``
are stored. For binocular files the ``eye`` option (``left``/``right``)
picks the eye used for the angles (default: the first recorded, left).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common

if TYPE_CHECKING:
    import xarray as xr

_EVENT_LABELS = {"EFIX": "fixation", "ESACC": "saccade", "EBLINK": "blink"}
_TIME = re.compile(r"\d+(?:\.\d+)?\Z")
_MSG = re.compile(r"MSG\s+(\d+(?:\.\d+)?)\s+(?:(-?\d+)\s+(?=\S))?(.*)")
_UNITS = {
    "gaze_x": "pixel",
    "gaze_y": "pixel",
    "pupil_size": "1",
    "gaze_vx": "degree s-1",
    "gaze_vy": "degree s-1",
    "resolution_x": "pixel degree-1",
    "resolution_y": "pixel degree-1",
    "input": "1",
    "target_x": "1",
    "target_y": "1",
    "target_distance": "mm",
}


def _num(tok: str) -> float:
    if tok in (".", "...", ""):
        return np.nan
    return float(tok)


def sample_columns(tokens: list[str], eyes: list[str]) -> list[str]:
    """Column names of the sample lines a ``SAMPLES`` (or ``START``) line declares.

    Examples
    --------
    >>> sample_columns("SAMPLES GAZE LEFT VEL RES INPUT RATE 500".split(), ["LEFT"])[3:]
    ['gaze_vx', 'gaze_vy', 'resolution_x', 'resolution_y', 'input']
    """
    sfx = [""] if len(eyes) == 1 else ["_" + e.lower() for e in eyes]
    cols = [f"{n}{s}" for s in sfx for n in ("gaze_x", "gaze_y", "pupil_size")]
    if "VEL" in tokens:
        cols += [f"{n}{s}" for s in sfx for n in ("gaze_vx", "gaze_vy")]
    if "RES" in tokens:
        cols += ["resolution_x", "resolution_y"]
    if "INPUT" in tokens:
        cols += ["input"]
    if "HTARGET" in tokens:
        cols += ["target_x", "target_y", "target_distance"]
    return cols


def _eyes(tokens: list[str]) -> list[str]:
    return [e for e in ("LEFT", "RIGHT") if e in tokens]


def parse_asc(path: Path) -> dict[str, Any]:
    """Parse an ASC file into plain lists (samples per column, events, settings).

    Returns
    -------
    dict
        ``time`` (ms, float64), ``columns`` (name -> float64 array),
        ``eyes``, ``rate`` (Hz, of the first block), ``events`` (time ms,
        label, context, duration ms), ``display``, ``blocks`` (count).
    """
    text = common.open_text(path)
    times: list[float] = []
    rows: dict[str, list[float]] = {}
    eyes: list[str] = []
    rate = None
    events: list[tuple[float, str, str, float]] = []
    display = None
    cols: list[str] | None = None
    in_block = False
    blocks = 0
    block_rate = None
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        if line[0].isdigit():
            if not in_block:
                continue  # calibration reports and other numbers outside START ... END
            toks = line.split()
            if not _TIME.match(toks[0]):
                raise FormatError(
                    f"{path}: line {lineno}: bad sample time {toks[0]!r}; expected a time stamp "
                    "in ms (digits, optional fraction) inside a START ... END block"
                )
            assert cols is not None
            if len(toks) < 1 + len(cols):
                raise FormatError(
                    f"{path}: line {lineno}: sample has {len(toks) - 1} fields, expected "
                    f"{len(cols)} ({' '.join(cols)}) as the block's SAMPLES line declares"
                )
            for name, tok in zip(cols, toks[1 : 1 + len(cols)], strict=True):
                try:
                    value = _num(tok)
                except ValueError:
                    raise FormatError(
                        f"{path}: line {lineno}: column {name}: expected a number or '.', "
                        f"found {tok!r}"
                    ) from None
                rows.setdefault(name, [np.nan] * len(times)).append(value)
            times.append(float(toks[0]))
            for values in rows.values():
                if len(values) < len(times):
                    values.append(np.nan)
            continue
        toks = line.split()
        head = toks[0]
        if head == "START":
            if len(toks) < 2 or not _TIME.match(toks[1]):
                raise FormatError(f"{path}: line {lineno}: malformed START line {line!r}")
            in_block, blocks = True, blocks + 1
            block_eyes = _eyes(toks) or eyes or ["LEFT"]
            if eyes and block_eyes != eyes and times:
                raise FormatError(
                    f"{path}: line {lineno}: recording block {blocks} records "
                    f"{'/'.join(block_eyes)}, earlier blocks {'/'.join(eyes)}; read them apart"
                )
            eyes = block_eyes
            cols = sample_columns(toks, eyes)
            block_rate = None
            events.append((float(toks[1]), "recording start", "recording", 0.0))
        elif head == "END":
            if in_block and len(toks) > 1 and _TIME.match(toks[1]):
                events.append((float(toks[1]), "recording end", "recording", 0.0))
            in_block = False
        elif head == "SAMPLES":
            sample_eyes = _eyes(toks) or eyes or ["LEFT"]
            if eyes and sample_eyes != eyes and times:
                raise FormatError(
                    f"{path}: line {lineno}: SAMPLES line declares {'/'.join(sample_eyes)}, "
                    f"earlier samples are {'/'.join(eyes)}"
                )
            eyes = sample_eyes
            cols = sample_columns(toks, eyes)
            if "RATE" in toks:
                try:
                    block_rate = float(toks[toks.index("RATE") + 1])
                except (IndexError, ValueError):
                    raise FormatError(f"{path}: line {lineno}: bad RATE in {line!r}") from None
                rate = rate or block_rate
        elif head in _EVENT_LABELS:
            try:
                eye = toks[1]
                start, end = float(toks[2]), float(toks[3])
            except (IndexError, ValueError):
                raise FormatError(
                    f"{path}: line {lineno}: malformed {head} event {line!r}"
                ) from None
            try:
                duration = float(toks[4])  # inclusive, as the manual defines it
            except (IndexError, ValueError):
                duration = end - start + (1000.0 / block_rate if block_rate else 1.0)
            label = _EVENT_LABELS[head]
            events.append((start, label, {"L": "left", "R": "right"}.get(eye, eye), duration))
        elif head == "MSG":
            m = _MSG.match(line)
            if m:
                offset = float(m.group(2)) if m.group(2) else 0.0
                msg = m.group(3).strip()
                events.append((float(m.group(1)) - offset, msg, "message", 0.0))
                if msg.startswith("DISPLAY_COORDS"):
                    try:
                        display = [float(v) for v in msg.split()[1:5]]
                    except ValueError:
                        display = None
    if not times:
        raise FormatError(
            f"{path}: no samples found inside START ... END blocks "
            f"({blocks} blocks; is it an EyeLink ASC file exported with samples?)"
        )
    return {
        "time": np.asarray(times, dtype=np.float64),
        "columns": {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()},
        "eyes": eyes or ["LEFT"],
        "rate": rate,
        "events": events,
        "display": display,
        "blocks": blocks,
    }


def read_eyelink(
    path: Path,
    *,
    screen_distance_m: float | None = None,
    screen_size_m: Any = None,
    eye: str | None = None,
    trial: str | None = None,
) -> xr.Dataset:
    """Read an EyeLink ASC file into a ``gaze`` dataset (stream ``eye``)."""
    from ..schemas import gaze

    path = Path(path)
    parsed = parse_asc(path)
    stamps = parsed["time"]
    origin = stamps[0]
    t = (stamps - origin) * 1e-3
    eyes = parsed["eyes"]
    variables: dict[str, Any] = {
        name: (("time_eye",), values, {"units": _UNITS[re.sub(r"_(left|right)$", "", name)]})
        for name, values in parsed["columns"].items()
    }
    recorded = [e.lower() for e in eyes]
    pick = (eye or recorded[0]).lower()
    if pick not in recorded:
        raise FormatError(
            f"{path}: option eye={eye!r}: expected one of the recorded eyes ({', '.join(recorded)})"
        )
    suffix = "_" + pick if len(eyes) > 1 else ""
    gx, gy = parsed["columns"]["gaze_x" + suffix], parsed["columns"]["gaze_y" + suffix]
    display = parsed["display"]
    size = None
    if isinstance(screen_size_m, str):
        size = [float(v) for v in screen_size_m.replace("x", ",").split(",") if v.strip()]
    elif screen_size_m is not None:
        size = [float(v) for v in screen_size_m]
    if display and size and screen_distance_m:
        res = [display[2] - display[0] + 1, display[3] - display[1] + 1]
        yaw, pitch = common.screen_angles(
            gx - display[0],
            gy - display[1],
            resolution_px=res,
            size_m=size,
            distance_m=float(screen_distance_m),
            where=f"{path}: ",
        )
        variables["eye_pitch"] = pitch
        variables["eye_yaw"] = (("time_eye",), yaw, {"units": "rad"})
    ev = parsed["events"]
    if ev:
        variables.update(
            common.event_variables(
                [(e[0] - origin) * 1e-3 for e in ev],
                [e[1] for e in ev],
                [e[2] for e in ev],
                [e[3] * 1e-3 for e in ev],
                [path.name] * len(ev),
            )
        )
    info = common.clock_info(t, path=path, stream="eye", rate_hz=parsed["rate"])
    info.update(source_file=str(path), device="SR Research EyeLink")
    info.update(common.origin_attrs(origin, "ms"))
    ds = gaze.from_numpy(
        {"eye": t},
        variables,
        trial=trial or common.trial_name(path),
        source_file=str(path),
        device="SR Research EyeLink",
        reader="cgstore.formats.readers.eyelink_asc",
        recorded_eyes=",".join(e.lower() for e in eyes),
        recording_blocks=int(parsed["blocks"]),
    )
    return common.annotate_clocks(ds, {"eye": info})


def read_asc(path: Path, **options: Any) -> dict[str, Any]:
    """Registry entry: ``{"/gaze/<trial>": dataset}``."""
    ds = read_eyelink(path, **options)
    return {f"/gaze/{ds.attrs['trial']}": ds}


def _sniff(path: Path, head: bytes) -> bool:
    return b"** CONVERTED FROM" in head or (b"\nSAMPLES\t" in head or b"\nSTART\t" in head)


FORMAT = register(
    FileFormat(
        name="eyelink_asc",
        description="SR Research EyeLink ASC (edf2asc) samples and events",
        extensions=(".asc",),
        read=read_asc,
        sniff=_sniff,
        priority=5,
        options=("screen_distance_m", "screen_size_m", "eye", "trial"),
    )
)

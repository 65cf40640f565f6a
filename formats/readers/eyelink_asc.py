"""SR Research EyeLink ``.asc`` files (edf2asc output): samples and events.

Samples: lines starting with a time stamp in milliseconds, then ``x y pupil``
(monocular) or ``xl yl pl xr yr pr`` (binocular, as the ``SAMPLES`` line
says), optional velocity/resolution columns and a flags field; ``.`` marks a
missing value (blink, track loss) and becomes NaN. The rate is the
``SAMPLES ... RATE`` value; gaps between ``START``/``END`` blocks are kept
as they are.

Events: ``EFIX``, ``ESACC``, ``EBLINK`` become ``event`` entries labelled
``fixation``, ``saccade``, ``blink`` (context: the eye, with durations);
``MSG`` lines become events labelled with the message text (context
``message``).

Clock: ``time_eye`` in seconds from the first sample; ``time_origin`` is the
first sample's tracker time (``"<ms> ms"``). Angles: with
``screen_distance_m`` and ``screen_size_m`` (w,h) options and the file's
``DISPLAY_COORDS`` message, gaze pixels become ``eye_pitch`` (positive down)
and ``eye_yaw``; without geometry only ``gaze_x``/``gaze_y`` are stored.
For binocular files the ``eye`` option (``left``/``right``) picks the eye
used for the angles (default: left).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common

_EVENT_LABELS = {"EFIX": "fixation", "ESACC": "saccade", "EBLINK": "blink"}


def _num(tok: str) -> float:
    if tok in (".", "...", ""):
        return np.nan
    return float(tok)


def parse_asc(path: Path) -> dict[str, Any]:
    """Parse an ASC file into plain lists (samples, events, messages, settings)."""
    text = common.open_text(path)
    samples: list[list[float]] = []
    eyes: list[str] = []
    rate = None
    events: list[tuple[float, str, str, float]] = []
    display = None
    n_cols = None
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        head = line.split(None, 1)[0]
        if head[0].isdigit():
            toks = line.split()
            try:
                t = float(toks[0])
            except ValueError:
                raise FormatError(f"{path}: line {lineno}: bad sample time {toks[0]!r}") from None
            want = 6 if len(eyes) == 2 else 3
            vals = []
            for tok in toks[1 : 1 + want]:
                try:
                    vals.append(_num(tok))
                except ValueError:
                    raise FormatError(
                        f"{path}: line {lineno}: expected a number or '.', found {tok!r}"
                    ) from None
            if len(vals) < want:
                raise FormatError(
                    f"{path}: line {lineno}: sample has {len(vals)} values, expected {want} "
                    f"({'binocular' if want == 6 else 'monocular'} x y pupil)"
                )
            if n_cols is None:
                n_cols = want
            elif n_cols != want:
                raise FormatError(f"{path}: line {lineno}: the sample layout changes mid-file")
            samples.append([t, *vals])
        elif head == "SAMPLES":
            toks = line.split()
            eyes = [e for e in ("LEFT", "RIGHT") if e in toks]
            if "RATE" in toks:
                try:
                    rate = float(toks[toks.index("RATE") + 1])
                except (IndexError, ValueError):
                    raise FormatError(f"{path}: line {lineno}: bad RATE in {line!r}") from None
        elif head in _EVENT_LABELS:
            toks = line.split()
            try:
                eye = toks[1]
                start, end = float(toks[2]), float(toks[3])
            except (IndexError, ValueError):
                raise FormatError(
                    f"{path}: line {lineno}: malformed {head} event {line!r}"
                ) from None
            events.append(
                (start, _EVENT_LABELS[head], {"L": "left", "R": "right"}.get(eye, eye), end - start)
            )
        elif head == "MSG":
            m = re.match(r"MSG\s+(\d+(?:\.\d+)?)\s+(?:-?\d+\s+)?(.*)", line)
            if m:
                msg = m.group(2).strip()
                events.append((float(m.group(1)), msg, "message", 0.0))
                if msg.startswith("DISPLAY_COORDS"):
                    try:
                        display = [float(v) for v in msg.split()[1:5]]
                    except ValueError:
                        display = None
    if not samples:
        raise FormatError(f"{path}: no samples found (is it an EyeLink ASC file with samples?)")
    return {
        "samples": np.asarray(samples, dtype=np.float64),
        "eyes": eyes or ["LEFT"],
        "rate": rate,
        "events": events,
        "display": display,
    }


def read_eyelink(
    path: Path,
    *,
    screen_distance_m: float | None = None,
    screen_size_m: Any = None,
    eye: str = "left",
    trial: str | None = None,
) -> Any:
    """Read an EyeLink ASC file into a ``gaze`` dataset (stream ``eye``)."""
    from ..schemas import gaze

    path = Path(path)
    parsed = parse_asc(path)
    s = parsed["samples"]
    origin = s[0, 0]
    t = (s[:, 0] - origin) * 1e-3
    eyes = parsed["eyes"]
    variables: dict[str, Any] = {}
    for k, name in enumerate(eyes):
        suffix = "" if len(eyes) == 1 else "_" + name.lower()
        x, y, pupil = s[:, 1 + 3 * k], s[:, 2 + 3 * k], s[:, 3 + 3 * k]
        variables[f"gaze_x{suffix}"] = (("time_eye",), x, {"units": "pixel"})
        variables[f"gaze_y{suffix}"] = (("time_eye",), y, {"units": "pixel"})
        variables[f"pupil_size{suffix}"] = (("time_eye",), pupil, {"units": "1"})
    pick = 0 if len(eyes) == 1 else [e.lower() for e in eyes].index(eye.lower())
    display = parsed["display"]
    size = None
    if isinstance(screen_size_m, str):
        size = [float(v) for v in screen_size_m.replace("x", ",").split(",") if v.strip()]
    elif screen_size_m is not None:
        size = [float(v) for v in screen_size_m]
    if display and size and screen_distance_m:
        res = [display[2] - display[0] + 1, display[3] - display[1] + 1]
        yaw, pitch = common.screen_angles(
            s[:, 1 + 3 * pick] - display[0],
            s[:, 2 + 3 * pick] - display[1],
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
    info.update(source_file=str(path), device="SR Research EyeLink", time_origin=f"{origin!r} ms")
    ds = gaze.from_numpy(
        {"eye": t},
        variables,
        trial=trial or common.trial_name(path),
        source_file=str(path),
        device="SR Research EyeLink",
        reader="cgstore.formats.readers.eyelink_asc",
        recorded_eyes=",".join(e.lower() for e in eyes),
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

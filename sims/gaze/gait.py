"""Gait events and cycles: heel strikes from the file's events or detected from foot markers.

Detection follows Zeni et al. (2008): a heel strike is a local maximum of
the heel's position ahead of the pelvis centre along the walking direction.
The walking direction is the mean horizontal velocity of the pelvis, or the
heel-to-toe direction on a treadmill (pelvis nearly at rest). Works for
overground and treadmill walking; running as well (the heel still leads
the pelvis most at contact).

Cycles: a *step* runs from one heel strike to the next of either foot; a
*stride* from one heel strike to the next of the same foot (two steps, so
two head-pitch peaks: :class:`~sims.gaze.model.Cycles` ``n_peaks=2``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from cgstore.formats.errors import NumericalError, SchemaError
from scipy.signal import find_peaks

from .model import Cycles
from .signals import marker_track, vertical_axis

STRIKE_LABELS = ("foot strike", "heel strike", "rhs", "lhs", "ic", "initial contact")


def strikes_from_events(ds: Any) -> dict[str, np.ndarray]:
    """Heel strikes per foot (``"left"``/``"right"``) from the trial's ``event_*`` variables.

    Recognises Vicon ``Foot Strike`` with context ``Left``/``Right`` and the
    labels ``RHS``/``LHS``. Empty arrays when the trial has no such events.
    """
    out = {"left": [], "right": []}
    if "event_time" not in ds:
        return {k: np.asarray(v, float) for k, v in out.items()}
    for t, label, ctx in zip(
        ds["event_time"].values,
        ds["event_label"].values,
        ds["event_context"].values if "event_context" in ds else [""] * ds.sizes["event"],
        strict=True,
    ):
        lab = str(label).strip().lower()
        c = str(ctx).strip().lower()
        if lab in ("rhs",) or (lab in STRIKE_LABELS and c.startswith("r")):
            out["right"].append(float(t))
        elif lab in ("lhs",) or (lab in STRIKE_LABELS and c.startswith("l")):
            out["left"].append(float(t))
    return {k: np.sort(np.asarray(v, float)) for k, v in out.items()}


def walking_direction(ds: Any, up: int, pelvis: Sequence[str], feet: Sequence[tuple[str, str]]):
    """Unit horizontal walking direction (3-vector)."""
    labels = {str(m) for m in ds["marker"].values}
    t = np.asarray(ds["time_mocap"].values)
    pel = [m for m in pelvis if m in labels]
    d = np.zeros(3)
    if pel:
        centre = np.nanmean(np.stack([marker_track(ds, m) for m in pel]), axis=0)
        ok = np.all(np.isfinite(centre), axis=1)
        if ok.sum() > 2:
            v = (centre[ok][-1] - centre[ok][0]) / max(t[ok][-1] - t[ok][0], 1e-9)
            v[up] = 0.0
            if np.linalg.norm(v) > 0.1:
                d = v
    if not np.any(d):
        pairs = [(h, to) for h, to in feet if h in labels and to in labels]
        if not pairs:
            raise SchemaError("cannot tell the walking direction: no pelvis or heel/toe markers")
        d = np.nanmean(
            np.concatenate([marker_track(ds, to) - marker_track(ds, h) for h, to in pairs]), axis=0
        )
        d[up] = 0.0
    n = np.linalg.norm(d)
    if not n > 0:
        raise NumericalError("walking direction has zero length")
    return d / n


def detect_heel_strikes(
    ds: Any,
    *,
    heels: dict[str, str] | None = None,
    toes: dict[str, str] | None = None,
    pelvis: Sequence[str] = ("LASI", "RASI", "LPSI", "RPSI", "SACR"),
    min_interval_s: float = 0.35,
    up: int | None = None,
) -> dict[str, np.ndarray]:
    """Heel-strike times per foot detected from the heel markers (Zeni et al. 2008).

    Returns
    -------
    dict
        ``{"left": times_s, "right": times_s}`` on the ``time_mocap`` clock.
    """
    heels = heels or {"left": "LHEE", "right": "RHEE"}
    toes = toes or {"left": "LTOE", "right": "RTOE"}
    if up is None:
        up = vertical_axis(ds)
    t = np.asarray(ds["time_mocap"].values, dtype=np.float64)
    rate = float(ds["time_mocap"].attrs.get("rate_hz", 1.0 / np.median(np.diff(t))))
    forward = walking_direction(ds, up, pelvis, [(heels[f], toes[f]) for f in heels if f in toes])
    labels = {str(m) for m in ds["marker"].values}
    pel = [m for m in pelvis if m in labels]
    if not pel:
        raise SchemaError(f"heel-strike detection needs pelvis markers (one of {list(pelvis)})")
    centre = np.nanmean(np.stack([marker_track(ds, m) for m in pel]), axis=0)
    out = {}
    for foot, heel in heels.items():
        rel = (marker_track(ds, heel) - centre) @ forward
        ok = np.isfinite(rel)
        if ok.sum() < 3:
            out[foot] = np.zeros(0)
            continue
        filled = np.interp(t, t[ok], rel[ok])
        span = np.nanmax(rel) - np.nanmin(rel)
        peaks, _ = find_peaks(
            filled, distance=max(1, int(min_interval_s * rate)), prominence=0.2 * span
        )
        out[foot] = t[peaks]
    return out


def step_cycles(strikes: dict[str, np.ndarray]) -> Cycles:
    """Steps between consecutive heel strikes of alternating feet."""
    events = sorted((float(t), f) for f, ts in strikes.items() for t in ts)
    start, end, foot = [], [], []
    for (t0, f0), (t1, f1) in zip(events[:-1], events[1:], strict=True):
        if f0 != f1 and t1 > t0:
            start.append(t0)
            end.append(t1)
            foot.append(f0)
    return Cycles(np.asarray(start), np.asarray(end), 1, "step", foot)


def stride_cycles(strikes: dict[str, np.ndarray], foot: str = "right") -> Cycles:
    """Strides between consecutive heel strikes of ``foot`` (two steps, two head peaks)."""
    ts = np.sort(np.asarray(strikes.get(foot, []), float))
    return Cycles(ts[:-1], ts[1:], 2, "stride", [foot] * max(0, ts.size - 1))


def trial_cycles(
    ds: Any, *, kind: str = "step", source: str = "auto", foot: str = "right"
) -> tuple[Cycles, str]:
    """The trial's cycles and where the heel strikes came from (``events`` or ``detected``).

    ``source``: ``"events"`` (the file's events), ``"stored"`` (the trial's
    ``cycle_start``/``cycle_end``, e.g. of a generated trial), ``"detect"``
    (foot markers), or ``"auto"``: events when there are at least two per
    foot, else stored cycles, else detection.
    """
    if source not in ("auto", "events", "stored", "detect"):
        raise SchemaError(f"cycle source {source!r}: expected auto, events, stored or detect")
    has_stored = "cycle_start" in ds and "cycle_end" in ds
    if source == "stored" or (
        source == "auto"
        and has_stored
        and min(len(v) for v in strikes_from_events(ds).values()) < 2
    ):
        if not has_stored:
            raise SchemaError("the trial has no stored cycles (cycle_start, cycle_end)")
        start = np.asarray(ds["cycle_start"].values, float)
        end = np.asarray(ds["cycle_end"].values, float)
        n = 2 if kind == "stride" else 1
        if kind == "stride":
            start, end = start[0:-1:2], end[1::2]
        return Cycles(start, end, n, kind, []), "stored"
    strikes = strikes_from_events(ds) if source in ("auto", "events") else None
    used = "events"
    if strikes is None or (source == "auto" and min(len(v) for v in strikes.values()) < 2):
        strikes = detect_heel_strikes(ds)
        used = "detected"
    if kind == "step":
        cycles = step_cycles(strikes)
    elif kind == "stride":
        cycles = stride_cycles(strikes, foot)
    else:
        raise SchemaError(f"cycle kind {kind!r}: expected step or stride")
    if cycles.start.size == 0:
        raise NumericalError(f"no complete {kind} cycle in the trial (heel strikes from {used})")
    return cycles, used

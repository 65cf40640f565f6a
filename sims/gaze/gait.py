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
from cgstore.formats.errors import NumericalError, ParameterError, SchemaError
from scipy.signal import find_peaks

from .model import Cycles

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


def walking_direction(pts: Any, up: int, pelvis: Sequence[str], feet: Sequence[tuple[str, str]]):
    """Unit horizontal walking direction (3-vector) of a :class:`~.bodypoints.Points` subject.

    The pelvis centre's net displacement when it moves more than 0.1 m/s on
    average; else (treadmill) the mean heel-to-toe direction.
    """
    d = np.zeros(3)
    if pelvis:
        centre = _centre(pts, pelvis)
        idx = np.flatnonzero(np.all(np.isfinite(centre), axis=1))
        if idx.size > 2:
            v = centre[idx[-1]] - centre[idx[0]]
            v[up] = 0.0
            duration = (idx[-1] - idx[0]) / pts.rate_hz
            if np.linalg.norm(v) / duration > 0.1:
                d = v
    if not np.any(d):
        if not feet:
            raise SchemaError(
                "cannot tell the walking direction: the pelvis does not move and there are "
                "no heel/toe points (name them with --foot-markers LHEEL,RHEEL,LTOE,RTOE)"
            )
        d = np.nanmean(np.concatenate([pts.track(to) - pts.track(h) for h, to in feet]), axis=0)
        d[up] = 0.0
    n = np.linalg.norm(d)
    if not n > 0:
        raise NumericalError("walking direction has zero length")
    return d / n


def _centre(pts: Any, names: Sequence[str]) -> np.ndarray:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames stay NaN
        return np.nanmean(np.stack([pts.track(m) for m in names]), axis=0)


def detect_heel_strikes(
    ds: Any,
    *,
    heels: dict[str, str] | None = None,
    toes: dict[str, str] | None = None,
    pelvis: Sequence[str] | None = None,
    foot_markers: Sequence[str] | None = None,
    subject: str | None = None,
    min_interval_s: float = 0.35,
    up: int | None = None,
) -> dict[str, np.ndarray]:
    """Heel-strike times per foot detected from heel markers or BVH foot joints (Zeni 2008).

    Parameters
    ----------
    heels, toes
        ``{"left": label, "right": label}``; default found by name for any
        marker set (:func:`.bodypoints.foot_landmarks`), or from ``foot_markers``
        (``LEFT_HEEL, RIGHT_HEEL[, LEFT_TOE, RIGHT_TOE]``).
    pelvis
        Pelvis labels (default: ASIS/PSIS/sacrum markers or the BVH hips);
        without any, the midpoint of the two heels is the reference.
    subject
        Label prefix of the walker (default: the subject with most landmarks).

    Returns
    -------
    dict
        ``{"left": times_s, "right": times_s}`` on the points' clock
        (``time_mocap`` for markers, ``time_bvh`` for a skeleton).
    """
    from .bodypoints import foot_landmarks, points
    from .bodypoints import vertical_axis as points_up

    pts = points(ds, subject)
    found_h, found_t, found_p = foot_landmarks(pts, foot_markers)
    heels = heels or found_h
    toes = toes if toes is not None else found_t
    pel = [p for p in (pelvis if pelvis is not None else found_p) if pts.find([p])]
    if up is None:
        up = points_up(pts)
    t = pts.times(ds)
    rate = pts.rate_hz
    forward = walking_direction(pts, up, pel, [(heels[f], toes[f]) for f in heels if f in toes])
    centre = _centre(pts, pel or list(heels.values()))
    out = {}
    for foot, heel in heels.items():
        rel = (pts.track(heel) - centre) @ forward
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


def compare_strikes(
    recorded: dict[str, np.ndarray], detected: dict[str, np.ndarray], *, tolerance_s: float = 0.15
) -> dict[str, Any]:
    """Match detected heel strikes to recorded ones (nearest, same foot, within ``tolerance_s``).

    Returns
    -------
    dict
        ``n_recorded``, ``n_detected``, ``n_matched``, ``missed`` (recorded
        strikes with no detection), ``extra`` (detections matching nothing)
        and ``mean_offset_s`` / ``max_abs_offset_s`` (detected minus recorded,
        over the matches; NaN without any).
    """
    offsets: list[float] = []
    missed = extra = n_rec = n_det = 0
    for foot in ("left", "right"):
        rec = np.sort(np.asarray(recorded.get(foot, []), float))
        det = np.sort(np.asarray(detected.get(foot, []), float))
        n_rec += rec.size
        n_det += det.size
        used = np.zeros(det.size, bool)
        for r in rec:
            if det.size == 0:
                missed += 1
                continue
            k = int(np.argmin(np.abs(det - r) + used * 1e9))
            if not used[k] and abs(det[k] - r) <= tolerance_s:
                used[k] = True
                offsets.append(float(det[k] - r))
            else:
                missed += 1
        extra += int((~used).sum())
    off = np.asarray(offsets)
    return {
        "n_recorded": n_rec,
        "n_detected": n_det,
        "n_matched": int(off.size),
        "missed": missed,
        "extra": extra,
        "mean_offset_s": float(off.mean()) if off.size else float("nan"),
        "max_abs_offset_s": float(np.abs(off).max()) if off.size else float("nan"),
    }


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
    ds: Any,
    *,
    kind: str = "step",
    source: str = "auto",
    foot: str = "right",
    foot_markers: Sequence[str] | None = None,
    subject: str | None = None,
) -> tuple[Cycles, str]:
    """The trial's cycles and where the heel strikes came from (``events`` or ``detected``).

    ``source``: ``"events"`` (the file's events), ``"stored"`` (the trial's
    ``cycle_start``/``cycle_end``, e.g. of a generated trial), ``"detect"``
    (heel markers or BVH foot joints, any marker set; ``foot_markers`` names
    them), or ``"auto"``: events when there are at least two per foot, else
    stored cycles, else detection. ``subject``: label prefix of the walker.
    """
    if source not in ("auto", "events", "stored", "detect"):
        raise ParameterError(f"cycle source {source!r}: expected auto, events, stored or detect")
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
        strikes = detect_heel_strikes(ds, foot_markers=foot_markers, subject=subject)
        used = "detected"
    if kind == "step":
        cycles = step_cycles(strikes)
    elif kind == "stride":
        cycles = stride_cycles(strikes, foot)
    else:
        raise ParameterError(f"cycle kind {kind!r}: expected step or stride")
    if cycles.start.size == 0:
        raise NumericalError(f"no complete {kind} cycle in the trial (heel strikes from {used})")
    return cycles, used

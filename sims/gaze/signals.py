"""Signals derived from a gaze trial: head pitch, eye pitch, foot height, resampling.

All angles radians, pitch positive looking *down*; lengths metres; every
function takes and returns arrays or xarray objects (no file parsing).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError, SchemaError

HEAD_PAIRS = (("LFHD", "LBHD"), ("RFHD", "RBHD"))
FOOT_MARKERS = ("LHEE", "RHEE", "LTOE", "RTOE")


def marker_track(ds: Any, name: str) -> np.ndarray:
    """Trajectory ``(time_mocap, 3)`` of marker ``name`` (float64, NaN where missing)."""
    labels = [str(m) for m in ds["marker"].values]
    if name not in labels:
        raise ParameterError(
            f"trial {ds.attrs.get('trial', '?')!r}: no marker {name!r}; markers: "
            f"{', '.join(labels[:40])}{' ...' if len(labels) > 40 else ''}"
        )
    return np.asarray(ds["marker_position"].values[:, labels.index(name)], dtype=np.float64)


def vertical_axis(ds: Any, *, head: Sequence[str] = ("RFHD", "LFHD", "RBHD", "LBHD")) -> int:
    """Index of the vertical axis: the one along which head markers sit highest above the feet."""
    labels = {str(m) for m in ds["marker"].values}
    top = [m for m in head if m in labels]
    bottom = [m for m in FOOT_MARKERS if m in labels]
    if not top or not bottom:
        return 2
    hi = np.nanmean(np.stack([marker_track(ds, m) for m in top]), axis=(0, 1))
    lo = np.nanmean(np.stack([marker_track(ds, m) for m in bottom]), axis=(0, 1))
    return int(np.argmax(np.abs(hi - lo)))


def pitch_of_vectors(v: np.ndarray, up: int) -> np.ndarray:
    """Pitch of direction vectors ``(n, 3)``: angle below the horizontal plane, radians."""
    horiz = np.delete(v, up, axis=1)
    return np.arctan2(-v[:, up], np.hypot(horiz[:, 0], horiz[:, 1]))


def head_pitch_from_markers(
    ds: Any,
    pairs: Sequence[tuple[str, str]] = HEAD_PAIRS,
    *,
    up: int | None = None,
) -> np.ndarray:
    """Head pitch from front/back head-marker pairs (Plug-in Gait LFHD-LBHD, RFHD-RBHD).

    Each pair gives the pitch of its back-to-front vector; the pairs are
    averaged where both are visible, one alone is used where the other
    is missing, NaN where none is.

    Returns
    -------
    numpy.ndarray
        ``(time_mocap,)`` radians, positive looking down. The value includes
        the markers' anatomical offset (Plug-in Gait front markers sit higher
        than the back ones, so upright heads read about -10 deg).

    Examples
    --------
    >>> import numpy as np
    >>> from cgstore.formats.schemas import gaze
    >>> pos = np.zeros((1, 2, 3), np.float32); pos[0, 0] = (0.1, 0, 1.6); pos[0, 1] = (0, 0, 1.7)
    >>> ds = gaze.from_numpy({"mocap": [0.0]}, {"marker": ["F", "B"], "marker_position": pos})
    >>> round(float(np.degrees(head_pitch_from_markers(ds, [("F", "B")], up=2)[0])), 1)
    45.0
    """
    if up is None:
        up = vertical_axis(ds)
    labels = {str(m) for m in ds["marker"].values}
    usable = [(f, b) for f, b in pairs if f in labels and b in labels]
    if not usable:
        raise SchemaError(
            f"trial {ds.attrs.get('trial', '?')!r}: no complete head-marker pair among "
            f"{list(pairs)}; pass pairs=[(front, back), ...] (CLI: --head-markers F/B,F/B)"
        )
    return mean_pair_pitch([marker_track(ds, f) - marker_track(ds, b) for f, b in usable], up)


def mean_pair_pitch(vectors: Sequence[np.ndarray], up: int) -> np.ndarray:
    """Mean pitch of back-to-front vectors ``[(time, 3), ...]``: over those seen, NaN if none."""
    pitches = np.stack([pitch_of_vectors(v, up) for v in vectors])
    with np.errstate(all="ignore"):
        count = np.sum(np.isfinite(pitches), axis=0)
        total = np.nansum(pitches, axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def head_pitch_from_imu(ds: Any, *, sign: float = -1.0, variable: str = "imu_pitch") -> np.ndarray:
    """Head pitch (positive down) from an IMU pitch stream (Pupil Labs: positive up -> sign -1)."""
    if variable not in ds:
        raise SchemaError(f"trial {ds.attrs.get('trial', '?')!r}: no IMU variable {variable!r}")
    return sign * np.asarray(ds[variable].values, dtype=np.float64)


def head_pitch_from_bvh(
    ds: Any,
    joint: str = "Head",
    *,
    forward: Sequence[float] | None = None,
    up: int | None = None,
) -> np.ndarray:
    """Head pitch from a BVH head joint's world orientation (``time_bvh``), radians.

    ``forward`` (the joint's forward axis in its own frame) and ``up`` default
    to the skeleton's rest pose (:func:`.skeleton.rest_frame`: facing away
    from its right-left axis; +Z, Y up for the usual BVH character).
    """
    from .skeleton import joint_pitch, rest_frame

    rest_up, rest_forward = rest_frame(ds)
    return joint_pitch(
        ds,
        joint,
        forward=tuple(rest_forward if forward is None else forward),
        up=rest_up if up is None else up,
    )


def foot_height(
    ds: Any, markers: Sequence[str] = FOOT_MARKERS, *, up: int | None = None
) -> dict[str, np.ndarray]:
    """Height of each foot marker above the floor (its 2nd percentile over the trial), m."""
    if up is None:
        up = vertical_axis(ds)
    labels = {str(m) for m in ds["marker"].values}
    return {m: above_floor(marker_track(ds, m)[:, up]) for m in markers if m in labels}


def above_floor(z: np.ndarray) -> np.ndarray:
    """Heights ``z`` above their floor level: the 2nd percentile over the trial (NaN kept)."""
    floor = np.nanpercentile(z, 2) if np.any(np.isfinite(z)) else 0.0
    return z - floor


def resample(
    values: np.ndarray,
    t_from: np.ndarray,
    t_to: np.ndarray,
    *,
    method: str = "linear",
    max_gap_s: float | str | None = "auto",
) -> tuple[np.ndarray, dict[str, Any]]:
    """Put a signal onto another stream's clock (only when asked; the method is returned).

    Parameters
    ----------
    values, t_from
        Signal and its clock (NaN samples are skipped, not interpolated through
        when the gap between valid neighbours exceeds ``max_gap_s``).
    max_gap_s
        Longest gap (s) between valid source samples that is bridged;
        ``"auto"`` (the default, safe): three nominal source periods, so a
        lost sample or two is bridged and a blink is not; ``None``: any gap
        (interpolates through blinks and track loss; only when asked).
    t_to
        Target clock; outside the source's range the result is NaN.
    method
        ``linear`` or ``nearest``.

    Returns
    -------
    values, attrs
        Resampled signal and attributes to store with it
        (``resample_method``, ``resampled_from_rate_hz``, ``max_gap_s``).
    """
    v = np.asarray(values, dtype=np.float64)
    tf = np.asarray(t_from, dtype=np.float64)
    tt = np.asarray(t_to, dtype=np.float64)
    ok = np.isfinite(v)
    if ok.sum() < 2:
        raise NumericalError("resample: fewer than two valid samples")
    tv, vv = tf[ok], v[ok]
    period = float(np.median(np.diff(tf))) if tf.size > 1 else np.inf
    if isinstance(max_gap_s, str):
        if max_gap_s != "auto":
            raise NumericalError(f"max_gap_s {max_gap_s!r}: expected seconds, 'auto' or None")
        max_gap_s = 3.0 * period
    if method == "linear":
        out = np.interp(tt, tv, vv, left=np.nan, right=np.nan)
    elif method == "nearest":
        idx = np.clip(np.searchsorted(tv, tt), 1, tv.size - 1)
        left_closer = (tt - tv[idx - 1]) <= (tv[idx] - tt)
        out = np.where(left_closer, vv[idx - 1], vv[idx])
        out[(tt < tv[0]) | (tt > tv[-1])] = np.nan
    else:
        raise NumericalError(f"resample method {method!r}: expected linear or nearest")
    if max_gap_s is not None:
        idx = np.clip(np.searchsorted(tv, tt), 1, tv.size - 1)
        out[(tv[idx] - tv[idx - 1]) > max_gap_s] = np.nan
    rate = 1.0 / period if tf.size > 1 else np.nan
    return out, {
        "resample_method": method,
        "resampled_from_rate_hz": float(rate),
        "max_gap_s": float(max_gap_s) if max_gap_s is not None else -1.0,
    }

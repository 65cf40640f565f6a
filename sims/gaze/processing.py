"""Recorded processing steps on trial curves: gap filling, zero-phase low-pass, % gait cycle.

Each step returns a new dataset whose changed variable carries the step in
its ``processing_history`` attribute and the dataset in its own (a JSON list
of ``{"step": ..., parameters ...}``, oldest first), so a stored trial says
what was done to it. Nothing here changes the input dataset.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError

if TYPE_CHECKING:
    import xarray as xr


def _history(attrs: dict[str, Any]) -> list[dict[str, Any]]:
    try:
        return list(json.loads(attrs.get("processing_history", "[]")))
    except (TypeError, ValueError):
        return []


def _record(ds: Any, variable: str, values: np.ndarray, step: dict[str, Any]) -> xr.Dataset:
    var = ds[variable]
    attrs = dict(var.attrs)
    attrs["processing_history"] = json.dumps([*_history(attrs), step])
    out = ds.assign({variable: (var.dims, values.astype(var.dtype, copy=False), attrs)})
    out.attrs["processing_history"] = json.dumps(
        [*_history(ds.attrs), {"variable": variable, **step}]
    )
    return out


def _stream(ds: Any, variable: str) -> tuple[str, np.ndarray, np.ndarray]:
    if variable not in ds:
        raise ParameterError(f"trial {ds.attrs.get('trial', '?')!r}: no variable {variable!r}")
    dim = str(ds[variable].dims[0])
    if not dim.startswith("time_"):
        raise ParameterError(f"{variable!r} is not a stream variable (first dimension {dim!r})")
    return dim, np.asarray(ds[dim].values, np.float64), np.asarray(ds[variable].values, float)


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the runs of True in ``ok``."""
    edges = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def fill_gaps(ds: Any, variable: str, *, max_gap_s: float, method: str = "spline") -> xr.Dataset:
    """Fill NaN gaps no longer than ``max_gap_s`` (cubic spline, or linear), per column.

    Longer gaps, and gaps at the start or end, stay NaN. Recorded as
    ``{"step": "fill_gaps", "method", "max_gap_s", "filled"}`` (samples filled).
    """
    from scipy.interpolate import CubicSpline

    if method not in ("spline", "linear"):
        raise NumericalError(f"fill_gaps method {method!r}: expected spline or linear")
    if not max_gap_s > 0:
        raise NumericalError(f"fill_gaps max_gap_s must be positive, got {max_gap_s!r}")
    dim, t, v = _stream(ds, variable)
    flat = v.reshape(v.shape[0], -1).copy()
    filled = 0
    for c in range(flat.shape[1]):
        y = flat[:, c]
        ok = np.isfinite(y)
        if ok.sum() < 4:
            continue
        fit = CubicSpline(t[ok], y[ok]) if method == "spline" else None
        for a, b in _runs(~ok):
            if a == 0 or b == y.size or t[b] - t[a - 1] > max_gap_s:
                continue
            y[a:b] = fit(t[a:b]) if fit is not None else np.interp(t[a:b], t[ok], y[ok])
            filled += int(b - a)
    step = {"step": "fill_gaps", "method": method, "max_gap_s": float(max_gap_s), "filled": filled}
    return _record(ds, variable, flat.reshape(v.shape), step)


def lowpass(ds: Any, variable: str, *, cutoff_hz: float, order: int = 4) -> xr.Dataset:
    """Zero-phase Butterworth low-pass (forward-backward, ``scipy.signal.filtfilt``).

    Filtered per run of valid samples (NaN gaps are never filtered across;
    runs too short for the filter are left as they are). The effective order
    is twice ``order`` (two passes). Recorded as ``{"step": "lowpass",
    "cutoff_hz", "order", "rate_hz", "zero_phase": true}``.
    """
    from scipy.signal import butter, filtfilt

    dim, t, v = _stream(ds, variable)
    rate = float(ds[dim].attrs.get("rate_hz", 1.0 / np.median(np.diff(t))))
    if not 0 < cutoff_hz < rate / 2:
        raise NumericalError(
            f"lowpass cutoff {cutoff_hz!r} Hz: expected between 0 and the Nyquist "
            f"frequency {rate / 2:g} Hz of {dim}"
        )
    b, a = butter(order, cutoff_hz / (rate / 2))
    pad = 3 * max(len(a), len(b))
    flat = v.reshape(v.shape[0], -1).copy()
    for c in range(flat.shape[1]):
        y = flat[:, c]
        for s, e in _runs(np.isfinite(y)):
            if e - s > pad:
                y[s:e] = filtfilt(b, a, y[s:e])
    step = {
        "step": "lowpass",
        "cutoff_hz": float(cutoff_hz),
        "order": int(order),
        "rate_hz": rate,
        "zero_phase": True,
    }
    return _record(ds, variable, flat.reshape(v.shape), step)


def normalise_cycles(
    t: np.ndarray, values: np.ndarray, starts: np.ndarray, ends: np.ndarray, points: int = 101
) -> dict[str, np.ndarray]:
    """A 1-D curve time-normalised to 0-100 % of each cycle, with mean and spread.

    Returns
    -------
    dict
        ``percent`` (points,), ``curves`` (cycle, points; NaN where the cycle
        has no valid samples near that phase), ``mean`` and ``std`` over
        cycles (NaN-aware), ``n`` (cycles with data at each point).
    """
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    pct = np.linspace(0.0, 100.0, points)
    curves = np.full((len(starts), points), np.nan)
    for k, (t0, t1) in enumerate(zip(starts, ends, strict=True)):
        sel = (t >= t0) & (t <= t1) & np.isfinite(v)
        if sel.sum() < 2:
            continue
        phase = (t[sel] - t0) / (t1 - t0) * 100.0
        curve = np.interp(pct, phase, v[sel], left=np.nan, right=np.nan)
        gaps = np.diff(phase)
        if gaps.size:  # not across gaps wider than 3 median sample spacings
            idx = np.clip(np.searchsorted(phase, pct), 1, phase.size - 1)
            curve[(phase[idx] - phase[idx - 1]) > 3 * np.median(gaps)] = np.nan
        curves[k] = curve
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(curves, axis=0)
            std = np.nanstd(curves, axis=0)
    return {
        "percent": pct,
        "curves": curves,
        "mean": mean,
        "std": std,
        "n": np.sum(np.isfinite(curves), axis=0),
    }

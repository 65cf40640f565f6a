"""Uncertainty over queries: bootstrap confidence intervals and paired significance tests.

A retrieval score is a mean over queries, and two methods run on the same
queries are paired. :func:`bootstrap_ci` resamples queries (percentile
interval); :func:`paired_randomisation_test` flips the sign of each query's
difference (Fisher's randomisation test, as ``ranx.compare`` and Smucker et
al. 2007 use it); :func:`paired_t_test` is Student's paired t-test. Every
resampling takes an explicit seed, so a report is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cgstore.formats.errors import ParameterError


@dataclass(frozen=True)
class Interval:
    """A mean with its bootstrap confidence interval."""

    mean: float
    low: float
    high: float


def _values(values: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size == 0:
        raise ParameterError(f"{what}: no values (no query scored)")
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"{what}: contains NaN or Inf")
    return v


def bootstrap_ci(
    values: np.ndarray,
    *,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Interval:
    """Mean of per-query ``values`` and its percentile bootstrap interval.

    Parameters
    ----------
    values
        (queries,) one score per query (or per-query differences).
    confidence
        Coverage of the interval, in (0, 1).
    n_resamples
        Bootstrap resamples (queries drawn with replacement).
    seed
        Seed of the resampling.

    Examples
    --------
    >>> ci = bootstrap_ci(np.array([0.0, 1.0, 1.0, 1.0]), seed=1)
    >>> ci.mean, ci.low <= ci.mean <= ci.high
    (0.75, True)
    """
    v = _values(values, "bootstrap")
    if not 0.0 < confidence < 1.0:
        raise ParameterError(f"confidence must be in (0, 1), got {confidence}")
    rng = np.random.default_rng(seed)
    means = np.empty(n_resamples)
    for s in range(0, n_resamples, 1000):  # bounded memory for many queries
        m = min(1000, n_resamples - s)
        means[s : s + m] = v[rng.integers(0, v.size, size=(m, v.size))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return Interval(float(v.mean()), float(lo), float(hi))


def paired_randomisation_test(
    a: np.ndarray, b: np.ndarray, *, n_resamples: int = 10_000, seed: int = 0
) -> float:
    """Two-sided p-value of "mean(a - b) = 0" by random sign flips of the paired differences.

    Returns ``(1 + #{|mean of flipped| >= |observed|}) / (1 + n_resamples)``,
    never 0 (Phipson & Smyth 2010).

    Examples
    --------
    >>> paired_randomisation_test(np.ones(12), np.zeros(12), seed=0) < 0.001
    True
    """
    d = _values(a, "paired test") - _values(b, "paired test")
    if d.size != np.size(b):
        raise ParameterError(f"paired test: {np.size(a)} and {np.size(b)} values, expected equal")
    obs = abs(d.mean())
    rng = np.random.default_rng(seed)
    hits = 0
    for s in range(0, n_resamples, 1000):
        m = min(1000, n_resamples - s)
        signs = rng.integers(0, 2, size=(m, d.size)) * 2 - 1
        hits += int((np.abs((signs * d).mean(axis=1)) >= obs - 1e-12).sum())
    return (1 + hits) / (1 + n_resamples)


def paired_t_test(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Student's paired t-test of "mean(a - b) = 0": (t statistic, two-sided p-value).

    Identical pairs (all differences 0) give ``(0.0, 1.0)``; a constant
    non-zero difference gives ``(+-inf, 0.0)``.
    """
    from scipy import stats

    d = _values(a, "paired t-test") - _values(b, "paired t-test")
    if d.size < 2:
        return 0.0, 1.0
    mean, sd = float(d.mean()), float(d.std(ddof=1))
    if sd == 0.0:
        return (0.0, 1.0) if mean == 0.0 else (float(np.copysign(np.inf, mean)), 0.0)
    t = mean / (sd / np.sqrt(d.size))
    return float(t), float(2.0 * stats.t.sf(abs(t), d.size - 1))

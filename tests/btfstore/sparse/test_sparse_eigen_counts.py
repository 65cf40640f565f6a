"""Exact eigenvalue counts of diagonal plus low-rank matrices against numpy.linalg.eigvalsh."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.sparse.eigen_counts import count_above, extreme_eigenvalues


def _problem(k, m, seed, cluster=False):
    rng = np.random.default_rng(seed)
    lam = np.sort(rng.uniform(0.1, 3.0, k))
    if cluster:  # many equal poles, and components that vanish on them (must deflate)
        lam = np.sort(np.r_[lam[: k - k // 3], np.ones(k // 3)])
    Y = rng.standard_normal((k, m)) * 0.3
    t = np.where(np.arange(m) % 2 == 0, 1.0, -1.0)
    if cluster:
        on = lam == 1.0
        Y[np.ix_(on, t > 0)] = 1e-17 * rng.standard_normal((int(on.sum()), int((t > 0).sum())))
    # keep G' positive definite (a Gram matrix): remove less than lam_min
    Y[:, t < 0] *= np.sqrt(0.05 / np.sum(Y[:, t < 0] ** 2))  # Weyl: lam_min(G') >= 0.05
    M = np.diag(lam) + (Y * t) @ Y.T
    ev = np.linalg.eigvalsh(M)
    return lam, np.ascontiguousarray(Y), t, ev


@pytest.mark.parametrize("cluster", [False, True])
@pytest.mark.parametrize(("k", "m"), [(5, 2), (60, 2), (60, 12), (200, 24)])
def test_counts_match_eigvalsh(k, m, cluster):
    lam, Y, t, ev = _problem(k, m, seed=k + m, cluster=cluster)
    gaps = np.diff(ev)
    mus = np.r_[ev[:-1] + gaps / 2, ev[0] - 0.01, ev[-1] + 0.01, ev + 1e-9 * ev[-1]]
    # points resolvable at all: not within rounding of an eigenvalue (eigvalsh's own accuracy)
    mus = [mu for mu in mus if np.min(np.abs(ev - mu)) > 1e-10 * ev[-1]]
    assert len(mus) >= k // 2
    for mu in mus:
        assert count_above(mu, lam, Y, t) == int(np.count_nonzero(ev > mu)), mu


@pytest.mark.parametrize("cluster", [False, True])
@pytest.mark.parametrize(("k", "m"), [(5, 2), (60, 2), (60, 12), (200, 24)])
def test_extreme_eigenvalues_match_eigvalsh(k, m, cluster):
    lam, Y, t, ev = _problem(k, m, seed=3 * k + m, cluster=cluster)
    lam_max, n_zero, low, exact = extreme_eigenvalues(lam, Y, t, 1e-13)
    assert exact and n_zero == 0
    assert lam_max == pytest.approx(ev[-1], rel=1e-12)
    assert low == pytest.approx(ev[0], rel=1e-11)


def test_numerically_zero_eigenvalues_are_counted():
    rng = np.random.default_rng(1)
    k = 30
    lam = np.sort(rng.uniform(0.5, 2.0, k))
    # remove three whole eigen-directions' worth: G' = diag(lam) - sum lam_i e_i e_i^T
    Y = np.zeros((k, 3))
    Y[[0, 4, 9], [0, 1, 2]] = np.sqrt(lam[[0, 4, 9]])
    t = -np.ones(3)
    lam_max, n_zero, low, exact = extreme_eigenvalues(lam, Y, t, 1e-13)
    ev = np.sort(np.delete(lam, [0, 4, 9]))
    assert exact and n_zero == 3
    assert low == pytest.approx(ev[0], rel=1e-12)
    assert lam_max == pytest.approx(ev[-1], rel=1e-12)


def test_kappa_bound_stops_only_when_kappa_exceeds_it():
    lam, Y, t, ev = _problem(80, 6, seed=11)
    kappa = np.sqrt(ev[-1] / ev[0])
    # a bound below the true kappa: may stop early, and what it returns bounds kappa from below
    hi, _, lo, exact = extreme_eigenvalues(lam, Y, t, 1e-13, 0.9 * kappa)
    ratio = np.sqrt(hi / lo)
    assert ratio > 0.9 * kappa and ratio <= kappa * (1 + 1e-10)
    # a bound above it: the exact values
    hi, _, lo, exact = extreme_eigenvalues(lam, Y, t, 1e-13, 1.1 * kappa)
    assert exact and np.sqrt(hi / lo) == pytest.approx(kappa, rel=1e-11)

"""Kwatra et al.'s robust texture energy: IRLS lowers sum ||x_p - z_p||^0.8 and converges."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.enlarge.patch_search import patch_corners
from cgstore.btfstore.enlarge.texture_optimisation import (
    KWATRA_ROBUST_EXPONENT,
    neighbourhood_distances,
    robust_m_step,
    texture_optimisation,
)
from cgstore.formats.errors import ParameterError


def _matches(seed: int = 0):
    """An exemplar, a start and fixed matches of which a tenth are outliers (wrong places)."""
    rng = np.random.default_rng(seed)
    n, H, W = 4, 12, 12
    E = rng.standard_normal((3, 16, 16))
    E[:, 8:, 8:] += 25.0  # a bright corner: matches there are outliers
    ys, xs = patch_corners(H, W, n, 1)
    qy = np.clip(ys + rng.integers(-1, 2, ys.size), 0, 4)
    qx = np.clip(xs + rng.integers(-1, 2, xs.size), 0, 4)
    out = rng.random(ys.size) < 0.1
    qy[out], qx[out] = 10, 10
    X0 = rng.standard_normal((3, H, W))
    return E, X0, ys, xs, qy, qx, n


def _robust_energy(X, E, ys, xs, qy, qx, n, r=KWATRA_ROBUST_EXPONENT):
    return float(np.sum(neighbourhood_distances(X, E, ys, xs, qy, qx, n) ** r))


def test_irls_lowers_the_robust_energy_below_the_least_squares_average_and_converges():
    E, X0, ys, xs, qy, qx, n = _matches()
    l2 = robust_m_step(E, X0, ys, xs, qy, qx, n, r=2.0).X  # the plain average (Eq. 2's M step)
    step = robust_m_step(E, X0, ys, xs, qy, qx, n, iterations=60)
    e = np.array(step.energies)
    assert np.all(np.diff(e) <= 1e-12 * e[0])  # majorise-minimise: never up
    assert abs(e[-1] - e[-2]) < 1e-8 * e[-1]  # converged
    assert e[-1] < 0.9 * _robust_energy(l2, E, ys, xs, qy, qx, n)
    # a stationary point of sum_p d_p^r: per texel, sum_p d_p^(r-2) (x - z_p) = 0
    d = neighbourhood_distances(step.X, E, ys, xs, qy, qx, n)
    w = d ** (KWATRA_ROBUST_EXPONENT - 2.0)
    grad = np.zeros_like(step.X)
    grad0 = np.zeros_like(step.X)
    d0 = neighbourhood_distances(l2, E, ys, xs, qy, qx, n)
    for dy in range(n):
        for dx in range(n):
            z = E[:, qy + dy, qx + dx]
            grad[:, ys + dy, xs + dx] += w * (step.X[:, ys + dy, xs + dx] - z)
            grad0[:, ys + dy, xs + dx] += d0 ** (KWATRA_ROBUST_EXPONENT - 2) * (
                l2[:, ys + dy, xs + dx] - z
            )
    assert np.linalg.norm(grad) < 1e-6 * np.linalg.norm(grad0)


def test_the_robust_average_ignores_outlier_votes():
    E, X0, ys, xs, qy, qx, n = _matches(1)
    clean = qy != 10
    l2 = robust_m_step(E, X0, ys, xs, qy, qx, n, r=2.0).X
    rob = robust_m_step(E, X0, ys, xs, qy, qx, n, iterations=40).X
    # the outliers are 25 brighter: least squares drags the texels they cover up by
    # about 25 x their share of votes, the robust estimate stays near the clean values
    clean_only = robust_m_step(E, X0, ys[clean], xs[clean], qy[clean], qx[clean], n, r=2.0).X
    assert np.abs(rob - clean_only).mean() < 0.25 * np.abs(l2 - clean_only).mean()


def test_exponent_two_is_the_plain_average_and_bad_exponents_are_refused():
    E, X0, ys, xs, qy, qx, n = _matches(2)
    got = robust_m_step(E, X0, ys, xs, qy, qx, n, r=2.0).X
    acc, cnt = np.zeros_like(X0), np.zeros(X0.shape[1:])
    for dy in range(n):
        for dx in range(n):
            acc[:, ys + dy, xs + dx] += E[:, qy + dy, qx + dx]
            cnt[ys + dy, xs + dx] += 1
    np.testing.assert_allclose(got, acc / cnt, rtol=1e-12)
    with pytest.raises(ParameterError, match=r"robust exponent must be in \(0, 2\], got 3"):
        robust_m_step(E, X0, ys, xs, qy, qx, n, r=3)
    with pytest.raises(ParameterError, match="robust exponent must be in"):
        texture_optimisation(E, E[:1], E[:1], robust_exponent=0)

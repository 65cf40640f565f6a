"""Portilla-Simoncelli statistics: building blocks against numpy/scipy, imposition on a texture."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.enlarge import ps_statistics as ps
from scipy import stats


def _texture(seed: int, shape: tuple[int, int]) -> np.ndarray:
    """A skewed, oriented texture: sin of a noise-warped ramp plus squared noise."""
    import cv2

    rng = np.random.default_rng(seed)
    b = cv2.GaussianBlur(rng.standard_normal(shape), (0, 0), 1.0)
    return np.sin(np.arange(shape[1])[None, :] * 0.8 + 3 * b) + 0.5 * b**2


def _groups(s: ps.PSStatistics) -> dict[str, np.ndarray]:
    cat = np.concatenate
    return {
        "pixel": np.array(s.pixel[1:]),
        "lowpass skew/kurtosis": np.array([m[2:] for m in s.lowpass_moments]).ravel(),
        "lowpass autocorrelation": cat([a.ravel() for a in s.lowpass_autocorr]),
        "highpass variance": np.array([s.highpass_variance]),
        "magnitude autocorrelation": cat([a.ravel() for b in s.magnitude_autocorr for a in b]),
        "magnitude orientations": cat([a.ravel() for a in s.magnitude_cov]),
        "magnitude parents": cat([a.ravel() for a in s.magnitude_parent_cov]),
        "real orientations": cat([a.ravel() for a in s.real_cov]),
        "real phase-doubled parents": cat([a.ravel() for a in s.real_parent_cov]),
    }


def _errors(image: np.ndarray, target: dict[str, np.ndarray], height: int) -> dict[str, float]:
    got = _groups(ps.ps_statistics(image, height))
    return {k: float(np.linalg.norm(got[k] - t) / np.linalg.norm(t)) for k, t in target.items()}


def test_moments_and_autocorrelation_match_scipy_and_a_direct_sum():
    rng = np.random.default_rng(0)
    x = rng.gamma(2.0, size=(12, 10))
    m, v, s, k = ps.moments(x)
    assert (m, v) == pytest.approx((x.mean(), x.var()))
    assert s == pytest.approx(stats.skew(x.ravel()))
    assert k == pytest.approx(stats.kurtosis(x.ravel(), fisher=False))
    ac = ps.autocorrelation(x, 5)
    c = x - x.mean()
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            direct = np.mean(c * np.roll(c, (dy, dx), axis=(0, 1)))
            assert ac[2 - dy, 2 - dx] == pytest.approx(direct, abs=1e-12)


def test_skewness_and_kurtosis_are_set_keeping_mean_and_variance():
    x = np.random.default_rng(1).standard_normal(5000)
    y = ps.impose_skew_kurtosis(x, 0.8, 4.5)
    assert stats.skew(y) == pytest.approx(0.8, abs=1e-2)  # the last kurtosis step moves it a bit
    assert stats.kurtosis(y, fisher=False) == pytest.approx(4.5, abs=1e-6)
    assert (y.mean(), y.var()) == pytest.approx((x.mean(), x.var()))
    z = ps.impose_skew_kurtosis(x, None, None, mean=2.0, variance=4.0)
    assert (z.mean(), z.var()) == pytest.approx((2.0, 4.0))


def test_covariance_adjustment_meets_both_targets_and_leaves_y_alone():
    rng = np.random.default_rng(2)
    N = 2000
    Y = rng.standard_normal((N, 2))
    Y -= Y.mean(axis=0)
    X = rng.standard_normal((N, 3)) + Y @ rng.standard_normal((2, 3))
    X -= X.mean(axis=0)
    Cx = np.array([[2.0, 0.3, 0.1], [0.3, 1.5, -0.2], [0.1, -0.2, 1.0]])
    Cxy = np.array([[0.5, 0.1], [0.0, -0.4], [0.2, 0.2]])
    out = ps.adjust_covariance(X, Cx, Y, Cxy)
    np.testing.assert_allclose(out.T @ out / N, Cx, atol=1e-10)
    np.testing.assert_allclose(out.T @ Y / N, Cxy, atol=1e-10)
    # already at the targets: unchanged (the map of least change is the identity)
    same = ps.adjust_covariance(X, X.T @ X / N, Y, X.T @ Y / N)
    np.testing.assert_allclose(same, X, atol=1e-10)


def test_autocorrelation_imposition_moves_to_the_target():
    a, b = _texture(0, (32, 32)), np.random.default_rng(3).standard_normal((32, 32))
    target = ps.autocorrelation(a, 7)
    out = ps.impose_autocorrelation(b, target, iterations=10)
    before = np.linalg.norm(ps.autocorrelation(b, 7) - target)
    assert np.linalg.norm(ps.autocorrelation(out, 7) - target) < 0.1 * before
    assert out.mean() == pytest.approx(b.mean())


def test_expand_interpolates_a_band_limited_signal_exactly():
    y, x = np.mgrid[0:8, 0:10]
    z = np.exp(2j * np.pi * (y / 8 + 2 * x / 10))
    Y, X = np.mgrid[0:16, 0:20] / 2.0
    np.testing.assert_allclose(ps.expand(z, (16, 20)), np.exp(2j * np.pi * (Y / 8 + 2 * X / 10)))
    d = ps.double_phase(np.array([2j, 0.0, -3.0]))
    np.testing.assert_allclose(d, [-2.0, 0.0, 3.0])


def test_a_texture_gets_the_exemplar_statistics():
    """From a blurred other realisation: every statistic moves to the exemplar's, as close as
    an unblurred realisation of the same texture is (these statistics are noisy at 32 x 32)."""
    import cv2

    height = 3
    target = _groups(ps.ps_statistics(_texture(0, (32, 32)), height))
    start = cv2.GaussianBlur(_texture(5, (40, 36)), (0, 0), 1.2)
    image = start
    for _ in range(6):
        image = ps.impose_ps_statistics(
            image, ps.ps_statistics(_texture(0, (32, 32)), height), height
        )
    before, after = _errors(start, target, height), _errors(image, target, height)
    spread = [_errors(_texture(s, (40, 36)), target, height) for s in (5, 6, 7)]
    for key in target:
        assert after[key] < before[key], (key, before[key], after[key])
        assert after[key] <= max(e[key] for e in spread), (key, after[key], spread)
    assert after["pixel"] < 0.02 and after["lowpass autocorrelation"] < 0.15

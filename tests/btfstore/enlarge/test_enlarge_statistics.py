"""Statistical synthesis: subband marginals of the exemplar, checked with pyrtools directly."""

from __future__ import annotations

import numpy as np
import pyrtools as pt
import pytest
from cgstore.btfstore.enlarge.statistical_synthesis import match_histogram, statistical_synthesis
from cgstore.formats.errors import ParameterError


def test_histogram_matching_gives_the_reference_distribution():
    rng = np.random.default_rng(0)
    x, ref = rng.standard_normal(500), rng.exponential(size=500)
    out = match_histogram(x, ref)
    np.testing.assert_allclose(np.sort(out), np.sort(ref))
    np.testing.assert_array_equal(np.argsort(out), np.argsort(x))  # order kept


@pytest.mark.parametrize("statistics", ["full", "subset"])
def test_exemplar_is_a_fixed_point(statistics):
    rng = np.random.default_rng(1)
    ex = rng.standard_normal((2, 32, 32))
    out = statistical_synthesis(ex, ex, statistics=statistics)
    np.testing.assert_allclose(out, ex, atol=1e-3 * np.abs(ex).max())


def test_blurred_image_gets_the_exemplar_subband_statistics():
    import cv2

    rng = np.random.default_rng(2)
    ex = rng.standard_normal((1, 32, 32)) ** 3
    blurred = cv2.GaussianBlur(rng.standard_normal((40, 48)), (0, 0), 3.0)[None]
    out = statistical_synthesis(blurred, ex, iterations=3, statistics="subset")
    a = pt.pyramids.SteerablePyramidFreq(out[0], height=3, order=3).pyr_coeffs
    b = pt.pyramids.SteerablePyramidFreq(ex[0], height=3, order=3).pyr_coeffs
    for key in ["residual_highpass", (0, 0), (0, 2), (1, 1), (2, 3)]:
        assert np.std(a[key]) == pytest.approx(np.std(b[key]), rel=0.3), key
    blurred_hp = pt.pyramids.SteerablePyramidFreq(blurred[0], height=3).pyr_coeffs
    assert np.std(blurred_hp["residual_highpass"]) < 0.2 * np.std(b["residual_highpass"])
    assert out.min() >= ex.min() and out.max() <= ex.max()


def test_only_fine_scales_when_asked():
    rng = np.random.default_rng(3)
    ex = 5 * rng.standard_normal((1, 32, 32))
    img = rng.standard_normal((1, 32, 32))
    out = statistical_synthesis(img, ex, matched_scales=0, iterations=1, statistics="subset")
    a = pt.pyramids.SteerablePyramidFreq(out[0], height=3).pyr_coeffs
    b = pt.pyramids.SteerablePyramidFreq(img[0], height=3).pyr_coeffs
    assert np.std(a[(2, 0)]) == pytest.approx(np.std(b[(2, 0)]), rel=0.3)  # coarse band untouched


def test_shape_errors():
    with pytest.raises(ParameterError, match="same k"):
        statistical_synthesis(np.zeros((2, 16, 16)), np.zeros((3, 16, 16)))
    with pytest.raises(ParameterError, match="unknown statistics 'all'; choose full|subset"):
        statistical_synthesis(np.zeros((1, 16, 16)), np.zeros((1, 16, 16)), statistics="all")
    with pytest.raises(ParameterError, match="too small for a steerable pyramid"):
        statistical_synthesis(np.zeros((1, 4, 16)), np.zeros((1, 16, 16)))

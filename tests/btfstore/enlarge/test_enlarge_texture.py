"""Texture optimisation: reproduces the exemplar when the target is the sample; input checks."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.enlarge.texture_optimisation import (
    resize_channels,
    texture_optimisation,
)
from cgstore.formats.errors import NumericalError, ParameterError


def _smooth(rng, shape, sigma=1.5):
    import cv2

    img = rng.standard_normal(shape[1:] + (shape[0],))
    return np.moveaxis(cv2.GaussianBlur(img, (0, 0), sigma).reshape(img.shape), -1, 0)


@pytest.mark.parametrize(("size", "r"), [(16, 0.8), (24, 0.8), (16, 2.0)])
def test_target_equal_to_sample_reproduces_the_exemplar(size, r):
    rng = np.random.default_rng(size)
    Z = 20 * _smooth(rng, (6, size, size))
    C = _smooth(rng, (3, size, size))
    out = texture_optimisation(Z, C, C, n_components=16, robust_exponent=r)
    np.testing.assert_allclose(out.Z, Z, atol=1e-10)
    assert [lv.factor for lv in out.levels] == [0.25, 0.5, 1.0]
    assert out.levels[-1].neighbourhood == 8 and out.levels[-1].converged
    # the energy is sum_p ||x_p - z_p||^r: rounding-level distances only
    assert out.levels[-1].energies[-1] < 1e-16 ** (r / 2) * np.sum(Z**2) ** (r / 2)


def test_stored_sample_reproduced_through_the_pipeline_inputs(wood_store, tmp_path):
    from cgstore.btfstore.enlarge.inputs import prepare_inputs

    inp = prepare_inputs(
        wood_store, None, "0,0,16,16", target_region="0,0,16,16", rank=12, work_dir=tmp_path
    )
    c = inp.constraints
    np.testing.assert_array_equal(c.images, c.sample_images)
    out = texture_optimisation(inp.Z, c.sample_images, c.images, lam=20000 * 64 / 22801)
    np.testing.assert_allclose(out.Z, inp.Z, atol=1e-9 * np.abs(inp.Z).max())


def test_a_shifted_target_is_copied_from_the_right_place():
    # the target is a crop of a larger texture whose left part is the sample: with
    # informative constraints the optimisation finds the overlap exactly
    rng = np.random.default_rng(7)
    big_Z = 10 * _smooth(rng, (4, 24, 24))
    big_C = _smooth(rng, (3, 24, 24))
    Z, C_S = big_Z[:, :, :20], big_C[:, :, :20]
    target_C = big_C[:, :, 4:]
    out = texture_optimisation(Z, C_S, target_C, levels=(1.0,), n_components=32, step=1)
    # columns 0..8 of the target are covered only by neighbourhoods inside the overlap
    np.testing.assert_allclose(out.Z[:, :, :9], big_Z[:, :, 4:13], atol=1e-9)


def test_resize_is_an_area_average_down():
    img = np.arange(2 * 4 * 4, dtype=float).reshape(2, 4, 4)
    down = resize_channels(img, (2, 2))
    np.testing.assert_allclose(down, img.reshape(2, 2, 2, 2, 2).mean(axis=(2, 4)))


def test_inconsistent_inputs_are_reported():
    rng = np.random.default_rng(0)
    Z, C = rng.random((4, 16, 16)), rng.random((3, 16, 16))
    with pytest.raises(ParameterError, match="C_S are 12 x 16 texels, expected the sample's 16"):
        texture_optimisation(Z, C[:, :12], C)
    with pytest.raises(ParameterError, match="2 constraint channels in C but 3 in C_S"):
        texture_optimisation(Z, C, rng.random((2, 20, 20)))
    with pytest.raises(ParameterError, match="must be \\(channel, y, x\\)"):
        texture_optimisation(Z, C, C[0])
    with pytest.raises(ParameterError, match="levels must increase"):
        texture_optimisation(Z, C, C, levels=(1.0, 0.5))
    bad = C.copy()
    bad[1, 2, 3] = np.inf
    with pytest.raises(NumericalError, match="constraint images C holds NaN or Inf"):
        texture_optimisation(Z, C, bad)


@pytest.mark.parametrize("shape", [(5, 7), (13, 11), (30, 22)])
def test_resize_works_for_any_channel_count_and_size(shape):
    """24 channels at non-integer ratios (OpenCV's area mode refuses > 4 channels there)."""
    import cv2

    image = np.random.default_rng(1).random((24, 18, 17))
    out = resize_channels(image, shape)
    assert out.shape == (24, *shape)
    interp = cv2.INTER_AREA if shape[0] <= 18 and shape[1] <= 17 else cv2.INTER_LINEAR
    for c in range(24):  # one channel at a time: OpenCV takes that at any ratio
        expected = cv2.resize(image[c], (shape[1], shape[0]), interpolation=interp)
        np.testing.assert_allclose(out[c], expected, rtol=0, atol=1e-12)

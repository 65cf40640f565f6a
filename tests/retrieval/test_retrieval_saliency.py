"""GBVS and spectral residual: R=G=B sketches, constant and small images, the Markov chains."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.retrieval.imageio import read_image, resize_square
from cgstore.retrieval.saliency.gbvs import (
    _column_normalise,
    activation,
    gbvs_saliency,
    normalise_activation,
    power_iteration,
)
from cgstore.retrieval.saliency.spectral import spectral_residual_saliency

MODELS = [gbvs_saliency, spectral_residual_saliency]


def _blob(h=64, w=64):
    img = np.full((h, w, 3), 60, np.uint8)
    img[h // 3 : h // 2, w // 2 : w // 2 + w // 6] = (230, 40, 40)
    return img


@pytest.mark.parametrize("model", MODELS)
def test_sketch_with_equal_channels_gives_finite_map(model, pacs_dir):
    path = sorted((pacs_dir / "sketch" / "horse").iterdir())[0]
    img = resize_square(read_image(path), 200)
    assert np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 1], img[..., 2])
    sal = model(img)
    assert sal.shape == (200, 200)
    assert np.isfinite(sal).all()
    assert sal.min() == 0.0 and sal.max() == 1.0
    # the drawing, not the white paper, attracts attention
    ink = img[..., 0] < 128
    assert sal[ink].mean() > sal[~ink].mean()


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("value", [0, 128, 255])
def test_constant_image_terminates_with_flat_map(model, value):
    sal = model(np.full((50, 70, 3), value, np.uint8))
    assert sal.shape == (50, 70)
    assert np.array_equal(sal, np.ones((50, 70)))


def test_constant_image_with_power_iteration_terminates():
    sal = gbvs_saliency(np.full((40, 40, 3), 7, np.uint8), solver="power", max_iter=50)
    assert np.array_equal(sal, np.ones((40, 40)))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("shape", [(9, 7), (31, 120), (1, 1), (100, 3)])
def test_small_images(model, shape):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (*shape, 3)).astype(np.uint8)
    sal = model(img)
    assert sal.shape == shape
    assert np.isfinite(sal).all() and sal.min() >= 0 and sal.max() <= 1


def test_gbvs_finds_a_colour_blob():
    sal = gbvs_saliency(_blob())
    around_blob = sal[18:36, 29:46].mean()
    assert around_blob > 0.3
    assert around_blob > 3 * sal[48:, :16].mean()


def test_power_iteration_equals_closed_form_equilibrium():
    img = resize_square(_blob(), 48)
    exact = gbvs_saliency(img, max_map_side=12)
    power = gbvs_saliency(img, max_map_side=12, solver="power", max_iter=20000, tol=1e-14)
    np.testing.assert_allclose(power, exact, atol=1e-6)


def test_activation_is_the_principal_eigenvector_of_the_chain():
    rng = np.random.default_rng(2)
    m = rng.random((6, 5))
    a = activation(m, 0.15)
    # independent: eigenvector of eigenvalue 1 of the column-stochastic matrix, by LAPACK
    yy, xx = np.mgrid[0:6, 0:5]
    p = np.stack([yy.ravel(), xx.ravel()], 1)
    d2 = ((p[:, None] - p[None]) ** 2).sum(-1)
    f = np.exp(-d2 / (2 * (0.15 * 5.5) ** 2))
    w = np.abs(m.ravel()[:, None] - m.ravel()[None]) * f
    mk = w / w.sum(0)
    vals, vecs = np.linalg.eig(mk)
    v = np.real(vecs[:, np.argmin(np.abs(vals - 1))])
    np.testing.assert_allclose(a.ravel(), v / v.sum(), atol=1e-10)
    n = normalise_activation(a, 0.06)
    w2 = a.ravel()[:, None] * np.exp(-d2 / (2 * (0.06 * 5.5) ** 2))
    vals, vecs = np.linalg.eig(w2 / w2.sum(0))
    v = np.real(vecs[:, np.argmin(np.abs(vals - 1))])
    np.testing.assert_allclose(n.ravel(), v / v.sum(), atol=1e-10)


def test_power_iteration_is_capped():
    a, b = 1e-4, 2e-4  # mixes in ~1e4 steps; equilibrium (2/3, 1/3)
    mk = np.array([[1 - a, b], [a, 1 - b]])
    v, iters = power_iteration(mk, 37, 1e-12)
    assert iters == 37 and np.isclose(v.sum(), 1.0) and v[0] < 0.6
    v, iters = power_iteration(mk, 10**6, 1e-13)
    assert iters < 10**6
    np.testing.assert_allclose(v, [2 / 3, 1 / 3], atol=1e-6)


def test_column_normalisation_of_an_edgeless_graph_has_no_nan():
    mk = _column_normalise(np.zeros((4, 4)))
    assert np.array_equal(mk, np.zeros((4, 4)))
    v, _ = power_iteration(mk, 10, 1e-9)
    assert np.isfinite(v).all()


def test_unknown_solver():
    with pytest.raises(ValueError, match="unknown solver 'magic'"):
        gbvs_saliency(_blob(), solver="magic")


def _attenuate_reference(data, border):
    """attenuateBordersGBVS.m transcribed line by line (1-based ranges)."""
    result = np.array(data, dtype=float)
    rows, cols = result.shape
    if border * 2 > rows:
        border = rows // 2
    if border * 2 > cols:
        border = cols // 2
    if border < 1:
        return result
    for n in range(1, border + 1):
        c = n / (border + 1)
        result[n - 1, :] *= c
        result[rows - n, :] *= c
    for n in range(1, border + 1):
        c = n / (border + 1)
        result[:, n - 1] *= c
        result[:, cols - n] *= c
    return result


@pytest.mark.parametrize(("shape", "border"), [((20, 31), 4), ((25, 25), 13), ((3, 9), 2)])
def test_attenuate_borders_equals_the_matlab_code(shape, border):
    from cgstore.retrieval.saliency.gbvs import attenuate_borders

    x = np.random.default_rng(0).random(shape)
    assert np.allclose(attenuate_borders(x, border), _attenuate_reference(x, border), atol=0)


@pytest.mark.parametrize("normalisation", ["power", "graph"])
def test_gbvs_default_is_the_release_pipeline(normalisation):
    """Master map = attenuate_4(sum over channels of mean(A^1.5)), the release's defaults."""
    from cgstore.retrieval.saliency.gbvs import attenuate_borders, feature_maps
    from cgstore.retrieval.weights import normalise_map

    img = _blob()
    maps = feature_maps(img, map_shape=(32, 32), border_px=13)
    master = np.zeros((32, 32))
    for channel in maps.values():
        acc = np.zeros((32, 32))
        for f in channel:
            if np.ptp(f) > 1e-6 * max(1.0, np.abs(f).max()):
                a = activation(f, 0.15)
                acc += a**1.5 if normalisation == "power" else normalise_activation(a, 0.06)
        master += acc / len(channel)
    ref = normalise_map(attenuate_borders(master, 4))
    got = gbvs_saliency(img, blur_frac=0.0, return_master=True, normalisation=normalisation)
    assert np.allclose(got, ref, atol=1e-12)
    if normalisation == "power":
        assert np.allclose(gbvs_saliency(img, blur_frac=0.0, return_master=True), ref)
    with pytest.raises(ValueError, match="unknown GBVS normalisation"):
        gbvs_saliency(img, normalisation="itti")

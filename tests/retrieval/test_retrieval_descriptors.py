"""Descriptor dimensions and parameters; FHOG against pyfhog; GIST padding; dense SIFT support."""

from __future__ import annotations

import numpy as np
import pyfhog
import pytest
from cgstore.retrieval.fhog import fhog, hog_grid, hog_weight_region, nhog
from cgstore.retrieval.gist import gabor_bank, gist
from cgstore.retrieval.imageio import read_image, resize_square
from cgstore.retrieval.sift_pyramid import (
    dense_sift,
    grid_keypoints,
    keep_salient,
    kmeans_vocabulary,
    pyramid_size,
    pyramid_weights,
    sp_sift,
    spatial_pyramid,
)


def _pacs(pacs_dir, domain, label, i=0, size=200):
    return resize_square(read_image(sorted((pacs_dir / domain / label).iterdir())[i]), size)


# ---------------------------------------------------------------- FHOG / NHOG


def test_fhog_dimensions_on_200px():
    h = fhog(np.zeros((200, 200, 3), np.uint8))
    assert h.shape == (23, 23, 31)  # 25 x 25 cells, border dropped
    assert hog_grid(200, 200) == (23, 23)
    assert hog_weight_region(200, 200) == (8, 192, 8, 192)
    assert hog_grid(10, 10) == (0, 0) and fhog(np.zeros((10, 10), np.uint8)).shape == (0, 0, 31)


@pytest.mark.parametrize("side", [64, 112, 200])
def test_fhog_equals_pyfhog_on_square_grey_images(pacs_dir, side):
    img = _pacs(pacs_dir, "sketch", "giraffe", 1, side)  # R=G=B: no colour-channel choice
    ours = fhog(img)
    ref = pyfhog.extract_fhog_features(np.ascontiguousarray(img), 8)
    ref = ref.reshape(ours.shape)  # row-major cells, 31 features each
    np.testing.assert_allclose(ours, ref, atol=2e-6)


def test_fhog_close_to_pyfhog_on_square_colour_images(pacs_dir):
    # pyfhog breaks ties between colour channels of equal gradient strength differently
    img = _pacs(pacs_dir, "photo", "elephant", 0, 112)
    ours = fhog(img)
    ref = pyfhog.extract_fhog_features(np.ascontiguousarray(img), 8).reshape(ours.shape)
    diff = np.abs(ours - ref)
    assert np.mean(diff < 1e-5) > 0.9
    assert diff.mean() < 1e-3


def test_fhog_feature_groups_and_truncation(pacs_dir):
    h = fhog(_pacs(pacs_dir, "photo", "horse"))
    assert h.min() >= 0
    assert h[..., :27].max() <= 0.4 + 1e-12  # 0.5 * 4 blocks * 0.2
    # contrast-insensitive bins fold the 18 signed ones: same order of magnitude, 9 of them
    assert h[..., 18:27].sum() > 0
    n = nhog(h)
    assert n.shape == h.shape and abs(n.mean()) < 1e-12
    np.testing.assert_allclose(n, h - h.mean())


# ---------------------------------------------------------------- GIST


def test_gist_dimensions_and_padding(pacs_dir):
    img = _pacs(pacs_dir, "art_painting", "house")
    g = gist(img)
    assert g.shape == (64, 4, 8) and g.size == 2048
    assert np.isfinite(g).all() and g.min() >= 0
    circular = gist(img, boundary_extension=0)
    rel = np.linalg.norm(g - circular) / np.linalg.norm(g)
    assert 0.05 < rel < 0.4  # the two classic implementations differ by ~17%


def test_gabor_bank_peaks_at_its_frequency_and_orientation():
    bank = gabor_bank(64, 64, (8, 8, 8, 8))
    assert bank.shape == (32, 64, 64)
    shifted = np.fft.fftshift(bank[0])  # scale 0, orientation 0
    r, c = np.unravel_index(shifted.argmax(), shifted.shape)
    fr = np.hypot(r - 32, c - 32) / 64
    assert fr == pytest.approx(0.3, abs=0.03)  # radial centre 0.3 cycles/pixel
    assert r == 32  # orientation 0: along the horizontal frequency axis


# ---------------------------------------------------------------- dense SIFT + pyramid


def test_dense_sift_grid_and_dimensions(pacs_dir):
    img = _pacs(pacs_dir, "photo", "dog")
    kps, desc = dense_sift(img)
    assert kps.shape == (576, 2) and desc.shape == (576, 128)  # 24 x 24 patches of 16 px
    np.testing.assert_array_equal(kps, grid_keypoints(200, 200))
    assert kps[:, 0].min() == 8 and kps[:, 0].max() == 192


def test_dense_sift_describes_its_patch_only(pacs_dir):
    img = _pacs(pacs_dir, "photo", "dog")
    _, base = dense_sift(img)
    idx = 10 * 24 + 10  # centre (88, 88)
    far = img.copy()
    far[:, :60] = 0  # > 24 px from the patch centre: outside the descriptor's support
    _, d_far = dense_sift(far)
    np.testing.assert_array_equal(d_far[idx], base[idx])
    near = img.copy()
    near[82:94, 82:94] = 255 - near[82:94, 82:94]
    _, d_near = dense_sift(near)
    assert np.abs(d_near[idx] - base[idx]).sum() > 50


def test_pyramid_sizes_and_weights():
    assert pyramid_size(400, 3) == 8400
    np.testing.assert_allclose(pyramid_weights(3), [0.25, 0.25, 0.5])
    kps = np.array([[10.0, 10.0], [190.0, 10.0], [190.0, 190.0]])
    h = spatial_pyramid(kps, np.array([0, 1, 1]), (200, 200), 2, 3)
    assert h.shape == (2 * 21,) and h.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(h[:2], [0.25 / 3, 0.5 / 3])  # level 0: counts / 3 * 1/4
    lvl1 = h[2:10].reshape(4, 2)  # 2 x 2 cells: (0,0) word 0, (0,1) word 1, (1,1) word 1
    np.testing.assert_allclose(lvl1, np.array([[1, 0], [0, 1], [0, 0], [0, 1]]) * 0.25 / 3)
    assert spatial_pyramid(np.zeros((0, 2)), np.zeros(0, int), (200, 200), 2, 3).sum() == 0


def test_va_keeps_only_salient_cells():
    kps = grid_keypoints(200, 200)
    w = np.zeros((8, 8))
    w[:4, :4] = 0.7  # the top-left quarter
    keep = keep_salient(kps, w, (200, 200))
    assert keep.sum() == int(((kps[:, 0] < 100) & (kps[:, 1] < 100)).sum())
    rng = np.random.default_rng(0)
    desc = rng.random((len(kps), 128)).astype(np.float32)
    vocab = desc[:5]
    full = sp_sift(kps, desc, vocab, (200, 200))
    va = sp_sift(kps, desc, vocab, (200, 200), weights=w)
    assert full.shape == va.shape and va.sum() == pytest.approx(1.0)
    lvl1 = va[5:25].reshape(4, 5)
    assert lvl1[1:].sum() == 0 and lvl1[0].sum() > 0  # only the top-left cell has features


def test_kmeans_recovers_separated_clusters():
    rng = np.random.default_rng(3)
    centres = rng.normal(0, 50, (6, 128))
    x = np.concatenate([c + rng.normal(0, 0.5, (40, 128)) for c in centres])
    v = kmeans_vocabulary(x, 6, seed=1)
    d = ((v[:, None, :] - centres[None]) ** 2).sum(-1)
    assert sorted(d.argmin(1).tolist()) == list(range(6))
    assert np.sqrt(d.min(1)).max() < 1.0
    with pytest.raises(ValueError, match="cannot make 500 words"):
        kmeans_vocabulary(x, 500)


def test_vlfeat_grid_keeps_the_border_cells(pacs_dir):
    """vl_hog's 25 x 25 grid: its inner cells are the voc cells, bit for bit."""
    img = resize_square(read_image(sorted((pacs_dir / "photo" / "dog").iterdir())[0]), 200)
    voc, vl = fhog(img), fhog(img, grid="vlfeat")
    assert vl.shape == (25, 25, 31) and hog_grid(200, 200, grid="vlfeat") == (25, 25)
    assert hog_weight_region(200, 200, grid="vlfeat") == (0, 200, 0, 200)
    assert np.array_equal(vl[2:-2, 2:-2], voc[1:-1, 1:-1])
    assert np.abs(vl[1:-1, 1:-1] - voc).max() > 0  # only the outer ring's normalisation moves
    with pytest.raises(ValueError, match="unknown HOG grid"):
        fhog(img, grid="dalal")


def test_gist_rescales_like_lmgist(pacs_dir):
    """LMgist stretches the grey image to 0-255: a brightness offset changes nothing."""
    from cgstore.retrieval.gist import gist_grey

    img = resize_square(read_image(sorted((pacs_dir / "photo" / "dog").iterdir())[0]), 64)
    dim = (img // 2).astype(np.uint8)  # 0..127
    bright = dim + np.uint8(100)  # 100..227: log(I + 1) alone is not offset-invariant
    assert np.allclose(gist(dim), gist(bright), rtol=1e-9, atol=1e-12)
    assert not np.allclose(gist(dim, rescale=False), gist(bright, rescale=False), rtol=1e-3)
    rgb = img.astype(np.float64)
    assert np.allclose(gist_grey(img, "mean", rescale=False), rgb.mean(axis=2))
    lum = gist_grey(img, "luminance", rescale=False)
    assert np.allclose(lum, rgb @ [0.299, 0.587, 0.114])

"""Nearest-neighbourhood search: k-d tree on PCA-reduced patches against brute force."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.enlarge.patch_search import (
    PatchIndex,
    PatchProjection,
    brute_force_nearest,
    patch_corners,
    patch_vectors,
)
from cgstore.formats.errors import ParameterError


def _images(seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((3, 14, 15)), rng.standard_normal((3, 11, 12))


def test_corners_cover_every_texel():
    ys, xs = patch_corners(11, 12, 4, step=3)
    cover = np.zeros((11, 12), int)
    for y, x in zip(ys, xs, strict=True):
        cover[y : y + 4, x : x + 4] += 1
    assert cover.min() >= 1
    with pytest.raises(ParameterError, match="patch size 5 exceeds the image of 4 x 9"):
        patch_corners(4, 9, 5)


def test_patch_vectors_are_the_slices():
    img, _ = _images()
    v = patch_vectors(img, np.array([2]), np.array([5]), 3)
    np.testing.assert_array_equal(v[0], img[:, 2:5, 5:8].ravel())


def test_exact_index_equals_brute_force_in_full_space():
    ex, query = _images(1)
    index = PatchIndex(ex, 3, None)
    ys, xs = patch_corners(11, 12, 3, step=2)
    qy, qx, dist = index.query(query, ys, xs)
    data = patch_vectors(ex, index.ys, index.xs, 3)
    idx, d_ref = brute_force_nearest(patch_vectors(query, ys, xs, 3), data)
    np.testing.assert_array_equal(qy, index.ys[idx])
    np.testing.assert_array_equal(qx, index.xs[idx])
    np.testing.assert_allclose(dist, d_ref, rtol=1e-9)


def test_reduced_index_equals_brute_force_on_the_projections():
    ex, query = _images(2)
    index = PatchIndex(ex, 4, 7, seed=5)
    ys, xs = patch_corners(11, 12, 4, step=1)
    qy, qx, _ = index.query(query, ys, xs)
    proj = index.projection
    full_q = patch_vectors(query, ys, xs, 4) - proj.mean.ravel()
    full_d = patch_vectors(ex, index.ys, index.xs, 4) - proj.mean.ravel()
    B = proj.basis.reshape(proj.n_components, -1)
    idx, _ = brute_force_nearest(full_q @ B.T, full_d @ B.T)
    np.testing.assert_array_equal(qy * 100 + qx, index.ys[idx] * 100 + index.xs[idx])


def test_pca_basis_is_the_leading_subspace_of_the_patches():
    ex, _ = _images(3)
    proj = PatchProjection.fit(ex, 3, 5, max_samples=10_000)
    ys, xs = patch_corners(14, 15, 3)
    X = patch_vectors(ex, ys, xs, 3)
    Xc = X - X.mean(axis=0)
    vt = np.linalg.svd(Xc, full_matrices=False)[2][:5]
    B = proj.basis.reshape(5, -1)
    np.testing.assert_allclose(B @ B.T, np.eye(5), atol=1e-10)
    # same subspace: the projector onto one equals the projector onto the other
    np.testing.assert_allclose(B.T @ B, vt.T @ vt, atol=1e-8)


def test_query_with_wrong_channel_count_is_rejected():
    ex, query = _images()
    index = PatchIndex(ex, 3, 4)
    with pytest.raises(ParameterError, match="query image has 2 channels, the exemplar 3"):
        index.query(query[:2], np.array([0]), np.array([0]))

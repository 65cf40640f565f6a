"""ABTF patches: extraction order, equal-weight blending, halo blocks (vs explicit loops)."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.sparse.patches import PatchGrid, blend_patches, extract_patches, halo_rows


def _loop_extract(images, p, stride):
    n, ny, nx = images.shape
    cols = []
    for y in range(0, ny - p + 1, stride):
        for x in range(0, nx - p + 1, stride):
            cols.append(np.concatenate([images[d, y : y + p, x : x + p].ravel() for d in range(n)]))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("p, stride", [(1, 1), (2, 2), (3, 3), (3, 1), (2, 1)])
def test_extract_matches_loop(p, stride):
    a = np.random.default_rng(1).random((3, 7, 8))
    grid = PatchGrid(7, 8, p, stride)
    np.testing.assert_array_equal(extract_patches(a, grid), _loop_extract(a, p, stride))
    assert grid.count == len(grid.origins())


def test_non_overlapping_counts():
    # the paper: 128x128 texels, 3x3 patches without overlap -> 42 x 42 = 1764 per material
    assert PatchGrid(128, 128, 3, 3).count == 1764


def test_blend_equal_weights_against_loop():
    rng = np.random.default_rng(2)
    p, ny, nx, n = 3, 6, 5, 2
    grid = PatchGrid(ny, nx, p, 1)
    cols = rng.random((n * p * p, grid.count))
    acc = np.zeros((n, ny, nx))
    cnt = np.zeros((ny, nx))
    for j, (y, x) in enumerate(grid.origins()):
        acc[:, y : y + p, x : x + p] += cols[:, j].reshape(n, p, p)
        cnt[y : y + p, x : x + p] += 1
    np.testing.assert_allclose(blend_patches(cols, grid), acc / cnt)
    assert cnt[0, 0] == 1 and cnt[2, 2] == 9


def test_blend_of_extract_is_identity_and_halo_blocks_agree():
    rng = np.random.default_rng(3)
    a = rng.random((2, 10, 6))
    p = 3
    full_grid = PatchGrid(10, 6, p, 1)
    cols = extract_patches(a, full_grid)
    # a linear map applied per patch, blended globally vs block by block with a halo
    W = rng.random((cols.shape[0], cols.shape[0]))
    full = blend_patches(W @ cols, full_grid)
    for y0, y1 in [(0, 3), (3, 7), (7, 10)]:
        h0, h1 = halo_rows(y0, y1, 10, p)
        g = PatchGrid(h1 - h0, 6, p, 1)
        part = blend_patches(W @ extract_patches(a[:, h0:h1], g), g)[:, y0 - h0 : y1 - h0]
        np.testing.assert_allclose(part, full[:, y0:y1], rtol=1e-12)
    np.testing.assert_allclose(blend_patches(cols, full_grid), a)


def test_bad_grids():
    with pytest.raises(ValueError, match="does not fit"):
        PatchGrid(2, 8, 3, 1)
    with pytest.raises(ValueError, match="patch columns"):
        blend_patches(np.zeros((9, 5)), PatchGrid(4, 4, 3, 1))

"""EM-PCA and eigenspace merging on stored BTFs against numpy's SVD (the Eckart-Young optimum)."""

import numpy as np
import pytest
from btfstore_fixtures import decaying_matrix, optimum, relative_error, store_matrix
from cgstore.btfstore.factorize.empca import empca
from cgstore.btfstore.factorize.merge import (
    EigenModel,
    fit_model,
    merge,
    merge_tree,
    merged_svd,
    orthonormality_error,
)

SHAPE = (4, 5, 3, 8, 6)  # 60 rows x 48 texels


@pytest.fixture()
def stored(tmp_path):
    B = decaying_matrix(60, 48, decay=0.8, seed=1)
    return store_matrix(tmp_path / "m.h5", B, SHAPE, rows_per_block=2)


def test_empca_reaches_the_optimum(stored):
    matrix, B = stored
    k = 8
    res = empca(matrix, k, tol=1e-10, max_iter=200, compute_v=True, compute_dtype=np.float64)
    assert res.converged and res.passes == res.iterations + 2  # range finder + V pass
    assert relative_error(B, res.U) <= optimum(B, k) * (1 + 1e-6)
    assert res.relative_error == pytest.approx(optimum(B, k), rel=1e-6)
    np.testing.assert_allclose(res.S, np.linalg.svd(B, compute_uv=False)[:k], rtol=1e-6)
    assert orthonormality_error(res.U) < 1e-12
    np.testing.assert_allclose(np.linalg.norm(res.V, axis=1), 1.0, rtol=1e-6)
    # the errors in the history only go down (subspace iteration is monotone)
    assert all(a >= b - 1e-12 for a, b in zip(res.history, res.history[1:], strict=False))


def test_empca_stops_on_tolerance_and_iteration_limit(stored):
    matrix, B = stored
    loose = empca(matrix, 8, tol=1e-2, max_iter=200)
    tight = empca(matrix, 8, tol=1e-10, max_iter=200)
    assert loose.converged and loose.iterations < tight.iterations
    capped = empca(matrix, 8, tol=0.0, max_iter=2, oversample=0)
    assert not capped.converged and capped.iterations == 2
    assert relative_error(B, capped.U) > optimum(B, 8)


@pytest.mark.parametrize("center", [False, True])
def test_merged_svd_vs_numpy(stored, center):
    matrix, B = stored
    k = 8
    res = merged_svd(matrix, k, compute_v=True, center=center, oversample=10)
    X = B - B.mean(axis=1, keepdims=True) if center else B
    s = np.linalg.svd(X, compute_uv=False)
    assert relative_error(X, res.U) <= optimum(X, k) * 1.02
    np.testing.assert_allclose(res.S, s[:k], rtol=1e-3)
    assert res.passes == 2
    recon = res.U @ np.diag(res.S) @ res.V + (res.mean[:, None] if center else 0.0)
    assert np.linalg.norm(B - recon) <= np.linalg.norm(B) * optimum(X, k) * 1.03 + 1e-12
    if center:
        np.testing.assert_allclose(res.mean, B.mean(axis=1), rtol=1e-12, atol=1e-15)


def test_merge_is_exact_when_nothing_is_truncated():
    rng = np.random.default_rng(3)
    B = rng.standard_normal((20, 30))
    parts = [fit_model(B[:, i : i + 5], 20) for i in range(0, 30, 5)]
    full = merge_tree(parts, 20)
    np.testing.assert_allclose(full.S, np.linalg.svd(B, compute_uv=False), rtol=1e-10)
    assert full.count == 30 and full.energy == pytest.approx(float(np.sum(B**2)))
    cparts = [fit_model(B[:, i : i + 7], 20, centred=True) for i in range(0, 30, 7)]
    cfull = merge_tree(cparts, 20)
    Bc = B - B.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(cfull.S, np.linalg.svd(Bc, compute_uv=False)[:20], rtol=1e-10)
    np.testing.assert_allclose(cfull.mean, B.mean(axis=1), rtol=1e-12)
    with pytest.raises(ValueError, match="centred with an uncentred"):
        merge(parts[0], cparts[0])


def test_thousand_merges_stay_orthonormal():
    rng = np.random.default_rng(7)
    n, k = 40, 6
    model = fit_model(rng.standard_normal((n, 3)), k)
    for _ in range(1000):
        block = rng.standard_normal((n, 3)) * rng.uniform(1e-3, 1e3)
        model = merge(model, fit_model(block, k), k)
    assert isinstance(model, EigenModel) and model.count == 3003
    assert orthonormality_error(model.U) < 1e-5
    assert orthonormality_error(model.U) < 1e-12  # in fact at rounding level


def test_grouped_fits_share_passes_and_equal_separate_fits(stored):
    from cgstore.btfstore.factorize.empca import empca_groups
    from cgstore.btfstore.factorize.merge import merged_svd_groups

    matrix, _ = stored
    groups, ranks = ((0,), (1, 2)), [4, 7]
    together = empca_groups(matrix, groups, ranks, tol=1e-9, max_iter=100, compute_v=True)
    merged = merged_svd_groups(matrix, groups, ranks, compute_v=True, center=True)
    for g, (channels, k) in enumerate(zip(groups, ranks, strict=True)):
        alone = empca(
            matrix.with_(channels=channels), k, tol=1e-9, max_iter=100, seed=g, compute_v=True
        )
        assert together[g].iterations == alone.iterations
        np.testing.assert_allclose(together[g].S, alone.S, rtol=1e-12)
        np.testing.assert_allclose(
            together[g].U * together[g].S @ together[g].V,
            alone.U * alone.S @ alone.V,
            atol=1e-12 * alone.S[0],
        )
        m_alone = merged_svd(matrix.with_(channels=channels), k, compute_v=True, center=True)
        np.testing.assert_allclose(merged[g].S, m_alone.S, rtol=1e-10)
        np.testing.assert_allclose(merged[g].mean, m_alone.mean, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.abs(merged[g].V), np.abs(m_alone.V), atol=1e-8)


def test_block_cache_reads_the_file_once_and_changes_nothing(stored, monkeypatch):
    from cgstore.btfstore.factorize import block_cache
    from cgstore.btfstore.factorize import matrix as matrix_module

    matrix, _ = stored
    reads = []
    original = matrix_module.BTFMatrix._read

    def counting(self, y0, y1, dtype=np.float64):
        reads.append((y0, y1))
        return original(self, y0, y1, dtype)

    monkeypatch.setattr(matrix_module.BTFMatrix, "_read", counting)
    f64 = {"tol": 1e-9, "max_iter": 50, "compute_v": True, "compute_dtype": np.float64}
    streamed = empca(matrix, 6, cache_bytes=0, **f64)
    n_streamed = len(reads)
    reads.clear()
    cached = empca(matrix, 6, **f64)
    assert streamed.passes == cached.passes > 3
    assert n_streamed == streamed.passes * 4  # 4 blocks per pass
    assert len(reads) == 4  # every block read once, then served from memory
    reads.clear()
    empca(matrix, 6, tol=1e-9, max_iter=50, compute_v=True)  # default float32 products
    assert len(reads) == 8  # once for the EM passes, once for the float64 V pass
    assert block_cache._BLOCK_CACHE == {}  # dropped after the fit
    np.testing.assert_array_equal(cached.S, streamed.S)
    np.testing.assert_array_equal(cached.V, streamed.V)


@pytest.mark.parametrize("block_texels", [None, "auto", 7, 1000])
def test_merge_block_widths(stored, block_texels):
    matrix, B = stored
    res = merged_svd(matrix, 8, block_texels=block_texels)
    assert relative_error(B, res.U) <= optimum(B, 8) * 1.02


def test_range_finder_start_finds_a_low_rank_subspace_in_one_pass(tmp_path):
    # rank 5 <= q: span(B Omega) is the column space, so one EM pass after the range
    # finder gives the exact SVD
    B = decaying_matrix(60, 48, rank=5, decay=0.5, seed=8)
    matrix, stored = store_matrix(tmp_path / "r5.h5", B, SHAPE, rows_per_block=2)
    U, s, _ = np.linalg.svd(stored, full_matrices=False)
    res = empca(matrix, 5, max_iter=1, tol=0.0, oversample=3, compute_dtype=np.float64)
    assert res.passes == 2 and res.iterations == 1
    np.testing.assert_allclose(res.S, s[:5], rtol=1e-10)
    # same subspace: the principal angles to numpy's U are zero
    cosines = np.linalg.svd(U[:, :5].T @ res.U, compute_uv=False)
    np.testing.assert_allclose(cosines, 1.0, atol=1e-10)
    assert empca(matrix, 5, max_iter=1, tol=0.0, init="random").passes == 1


def test_krylov_window_beats_plain_em_per_pass(stored):
    # same passes, same start: the Rayleigh-Ritz over two iterates is closer to the optimum
    matrix, B = stored
    k = 8
    errors = {
        w: relative_error(B, empca(matrix, k, max_iter=3, tol=0.0, oversample=2, window=w).U)
        for w in (1, 2)
    }
    assert optimum(B, k) <= errors[2] < errors[1]
    with pytest.raises(ValueError, match="window"):
        empca(matrix, k, window=0)
    with pytest.raises(ValueError, match="init"):
        empca(matrix, k, init="svd")

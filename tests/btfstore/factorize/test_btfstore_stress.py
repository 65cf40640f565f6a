"""Stress cases: 1e6 dynamic range in float32, rank-deficient and narrow blocks, zeros, NaN."""

import numpy as np
import pytest
from btfstore_fixtures import decaying_matrix, optimum, relative_error, store_matrix
from cgstore.btfstore.factorize.empca import empca
from cgstore.btfstore.factorize.merge import merged_svd, orthonormality_error
from cgstore.formats.errors import NumericalError

SHAPE = (4, 5, 3, 8, 6)


def test_float32_with_1e6_dynamic_range(tmp_path):
    rng = np.random.default_rng(2)
    B = decaying_matrix(60, 48, decay=0.7, seed=2)
    B = np.abs(B) * np.logspace(-3, 3, 48)[rng.permutation(48)][None, :]  # texels 1e-3..1e3
    matrix, stored = store_matrix(tmp_path / "hdr.h5", B, SHAPE, rows_per_block=3)
    assert stored.max() / stored[stored > 0].min() > 1e6
    s = np.linalg.svd(stored, compute_uv=False)
    for k in (4, 12):
        em = empca(matrix, k, tol=1e-12, max_iter=300, compute_dtype=np.float64)
        assert relative_error(stored, em.U) <= optimum(stored, k) * (1 + 1e-6)
        np.testing.assert_allclose(em.S, s[:k], rtol=1e-6)
        mg = merged_svd(matrix, k)
        assert relative_error(stored, mg.U) <= optimum(stored, k) * 1.02


@pytest.mark.parametrize("method", ["empca", "merge"])
def test_rank_deficient_and_blocks_narrower_than_k(tmp_path, method):
    B = decaying_matrix(60, 48, rank=3, seed=4)
    shape = (4, 5, 3, 24, 2)  # 2 texels per row: every block narrower than k
    matrix, stored = store_matrix(tmp_path / "r3.h5", B, shape, rows_per_block=1)
    k = 8
    if method == "empca":
        res = empca(matrix, k, tol=1e-12, max_iter=100, compute_v=True)
    else:
        res = merged_svd(matrix, k, compute_v=True)
    assert res.S.shape == (k,) and np.isfinite(res.U).all() and np.isfinite(res.V).all()
    assert orthonormality_error(res.U) < 1e-10
    assert np.all(res.S[3:] < 1e-6 * res.S[0])
    recon = res.U @ np.diag(res.S) @ res.V
    assert np.linalg.norm(stored - recon) < 1e-6 * np.linalg.norm(stored)


@pytest.mark.parametrize("method", ["empca", "merge"])
def test_all_zero_texels_and_all_zero_matrix(tmp_path, method):
    B = decaying_matrix(60, 48, seed=5)
    B[:, 6:18] = 0.0  # two texel rows of all-zero ABRDFs
    matrix, stored = store_matrix(tmp_path / "z.h5", B, SHAPE, rows_per_block=2)
    fit = (
        (lambda m, k: empca(m, k, tol=1e-12, max_iter=300, compute_v=True))
        if method == "empca"
        else (lambda m, k: merged_svd(m, k, compute_v=True))
    )
    res = fit(matrix, 6)
    assert np.isfinite(res.V).all()
    assert np.allclose(res.V[:, 6:18], 0.0)
    assert relative_error(stored, res.U) <= optimum(stored, 6) * 1.02
    zero, _ = store_matrix(tmp_path / "zero.h5", np.zeros((60, 48)), SHAPE)
    res0 = fit(zero, 4)
    assert res0.relative_error == 0.0 and np.all(res0.S == 0.0)
    assert np.isfinite(res0.U).all() and np.all(res0.V == 0.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("method", ["empca", "merge"])
def test_nan_input_names_the_block(tmp_path, bad, method):
    B = decaying_matrix(60, 48, seed=6)
    B[7, 5 * 6 + 2] = bad  # texel (y=5, x=2)
    matrix, _ = store_matrix(tmp_path / "nan.h5", B, SHAPE, rows_per_block=2)
    fit = empca if method == "empca" else merged_svd
    with pytest.raises(
        NumericalError,
        match=r"nan\.h5:/btf/m: variable 'reflectance': column "
        r"block y 4:6 .*NaN or Inf, first at row 7, texel \(y=5, x=2\)",
    ):
        fit(matrix, 4)

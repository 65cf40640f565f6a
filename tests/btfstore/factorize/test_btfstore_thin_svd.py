"""The Gram route of the merge leaves equals LAPACK's SVD, and falls back where it would not."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.factorize.merge import fit_model, thin_left_svd


def _check_against_lapack(B: np.ndarray, k: int, rtol: float) -> None:
    U, S = thin_left_svd(B, k)
    U_ref, S_ref, _ = np.linalg.svd(B, full_matrices=False)
    kept = min(k, S_ref.size)
    assert U.shape == (B.shape[0], kept) and S.shape == (kept,)
    np.testing.assert_allclose(S, S_ref[:kept], rtol=rtol, atol=S_ref[0] * 1e-13)
    np.testing.assert_allclose(U.T @ U, np.eye(kept), atol=1e-12)
    # the same subspace: the projection of B equals LAPACK's rank-k projection
    P = U @ (U.T @ B)
    P_ref = U_ref[:, :kept] @ (U_ref[:, :kept].T @ B)
    assert np.linalg.norm(P - P_ref) <= 1e-9 * np.linalg.norm(B)


@pytest.mark.parametrize("decades", [0, 3, 5])
def test_gram_route_matches_lapack_on_tall_blocks(decades):
    rng = np.random.default_rng(decades)
    B = rng.standard_normal((3000, 96)) * np.logspace(0, -decades, 96)
    _check_against_lapack(B, 32, rtol=1e-10)


def test_wide_ill_conditioned_and_rank_deficient_blocks_fall_back():
    rng = np.random.default_rng(7)
    # kept values span 1e-9: beyond the Gram route's range, LAPACK must be used
    B = rng.standard_normal((2000, 40)) * np.logspace(0, -9, 40)
    _check_against_lapack(B, 40, rtol=1e-6)
    # rank 3 block asked for 10 components: the leading 3 are right, the rest are ~0
    low = rng.standard_normal((2000, 3)) @ rng.standard_normal((3, 50))
    U, S = thin_left_svd(low, 10)
    assert U.shape == (2000, 10) and np.all(S[3:] <= 1e-10 * S[0])
    np.testing.assert_allclose(U.T @ U, np.eye(10), atol=1e-12)
    # narrow block (fewer rows than 4 x columns) and an all-zero block
    _check_against_lapack(rng.standard_normal((100, 60)), 20, rtol=1e-12)
    U0, S0 = thin_left_svd(np.zeros((500, 20)), 5)
    assert np.all(S0 == 0) and np.isfinite(U0).all()


def test_fit_model_energy_and_centred_form_unchanged():
    rng = np.random.default_rng(3)
    B = rng.standard_normal((1200, 64)) + 5.0
    m = fit_model(B, 8, centred=True)
    C = B - B.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(m.S, np.linalg.svd(C, compute_uv=False)[:8], rtol=1e-10)
    assert m.energy == pytest.approx(float((C**2).sum()), rel=1e-12)


@pytest.mark.parametrize("decades", [0, 4, 10, 20])
def test_qr_tall_is_a_qr_at_any_conditioning(decades):
    from cgstore.btfstore.factorize.empca import qr_tall

    rng = np.random.default_rng(decades)
    A = rng.standard_normal((2000, 24)) * np.logspace(0, -decades, 24)
    Q, R = qr_tall(A)
    np.testing.assert_allclose(Q.T @ Q, np.eye(24), atol=1e-12)
    assert np.allclose(np.triu(R), R)
    np.testing.assert_allclose(Q @ R, A, atol=1e-13 * np.abs(A).max())

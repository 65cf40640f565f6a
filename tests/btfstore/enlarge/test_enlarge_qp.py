"""The constrained QP of Eq. 4-6: closed form against KKT solves, null-space references, 1e-8."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.enlarge.constrained_qp import (
    alternate_synthesis_and_qp,
    constraint_residual,
    kkt_matrix,
    solve_equality_qp,
)
from cgstore.formats.errors import NumericalError, ParameterError
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import null_space


def _problem(m=6, k=16, P=50, seed=0):
    rng = np.random.default_rng(seed)
    U = np.linalg.qr(rng.standard_normal((200, k)))[0]
    A = U[rng.choice(200, m, replace=False)]  # rows of an orthonormal basis, as in the paper
    return A, rng.standard_normal((m, P)), rng.standard_normal((k, P)), rng.standard_normal((k, P))


@pytest.mark.parametrize("alpha,beta", [(1.0, 1.0), (0.3, 2.0), (1.0, 0.0)])
def test_closed_form_equals_kkt_solve(alpha, beta):
    A, b, b1, b2 = _problem()
    sol = solve_equality_qp(A, b, b1, b2, alpha=alpha, beta=beta)
    K = kkt_matrix(A, alpha, beta)
    rhs = np.vstack([2 * (alpha * b1 + beta * b2), b])  # [-c; b]
    ref = np.linalg.solve(K, rhs)
    k = A.shape[1]
    np.testing.assert_allclose(sol.x, ref[:k], atol=1e-10)
    np.testing.assert_allclose(sol.nu, ref[k:], atol=1e-8)
    assert sol.rank == A.shape[0]


def test_constraints_hold_to_1e8_and_optimum_matches_null_space():
    A, b, b1, b2 = _problem(m=10, k=32, P=400, seed=1)
    b = 50.0 * b  # constraint values of the size of log-coded images
    sol = solve_equality_qp(A, b, b1, b2, alpha=1.0, beta=3.0)
    assert constraint_residual(A, b, sol.x) < 1e-8
    # independent reference: x = x_p + N y minimising f over the null space N of A
    N = null_space(A)
    xp = np.linalg.lstsq(A, b, rcond=None)[0]
    x0 = (1.0 * b1 + 3.0 * b2) / 4.0
    ref = xp + N @ (N.T @ (x0 - xp))
    np.testing.assert_allclose(sol.x, ref, atol=1e-9)


def test_dependent_rows_give_the_nearest_feasible_point():
    A, b, b1, b2 = _problem(m=4, k=8, P=20, seed=2)
    A2 = np.vstack([A, A[:1] * 2.0])  # a repeated (scaled) constraint, consistent
    b2_ = np.vstack([b, b[:1] * 2.0])
    sol = solve_equality_qp(A2, b2_, b1, b2)
    ref = solve_equality_qp(A, b, b1, b2)
    assert sol.rank == 4
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-10)
    assert constraint_residual(A2, b2_, sol.x) < 1e-8


def test_bad_inputs_are_reported():
    A, b, b1, b2 = _problem()
    with pytest.raises(ParameterError, match=r"b has shape \(3, 50\), expected \(6, 50\)"):
        solve_equality_qp(A, b[:3], b1, b2)
    with pytest.raises(ParameterError, match="must both be"):
        solve_equality_qp(A, b, b1[:3], b2)
    with pytest.raises(ParameterError, match="alpha \\+ beta > 0"):
        solve_equality_qp(A, b, b1, b2, alpha=0.0, beta=0.0)
    b1 = b1.copy()
    b1[0, 0] = np.nan
    with pytest.raises(NumericalError, match="b1 holds NaN"):
        solve_equality_qp(A, b, b1, b2)


def test_alternation_converges_to_the_fixed_point():
    # synthesis R -> 0.5 R + T is a contraction; with alpha = beta the loop
    # R <- P(0.75 R + 0.5 T) has the fixed point R* = P-projection solved below.
    A, b, _, _ = _problem(m=3, k=5, P=12, seed=3)
    rng = np.random.default_rng(4)
    T = rng.standard_normal((5, 3, 4))
    bimg = b.reshape(3, 3, 4)
    R0 = rng.standard_normal((5, 3, 4))
    out = alternate_synthesis_and_qp(R0, A, bimg, lambda R: 0.5 * R + T, tol=1e-12, max_iter=200)
    assert out.converged and len(out.changes) < 200
    assert max(out.residuals) < 1e-8
    # fixed point: R = Pi(0.75 R + 0.5 T), Pi(y) = y - A^+ (A y - b)
    Pi = np.eye(5) - np.linalg.pinv(A) @ A
    c = np.linalg.pinv(A) @ b
    lhs = np.eye(5) - 0.75 * Pi
    ref = np.linalg.solve(lhs, 0.5 * Pi @ T.reshape(5, -1) + c)
    np.testing.assert_allclose(out.Z.reshape(5, -1), ref, atol=1e-9)
    np.testing.assert_allclose(out.Z_first_synthesis, 0.5 * R0 + T)


def test_alternation_rejects_constraint_images_of_the_wrong_size():
    A, b, _, _ = _problem(m=3, k=5, P=12)
    with pytest.raises(ParameterError, match="constraint images are 4 x 3 texels, the synthesised"):
        alternate_synthesis_and_qp(np.zeros((5, 3, 4)), A, b.reshape(3, 4, 3), lambda R: R)


@settings(max_examples=40, deadline=None)
@given(
    m=st.integers(1, 6),
    extra=st.integers(0, 10),
    alpha=st.floats(0.0, 5.0),
    beta=st.floats(0.1, 5.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_kkt_conditions_hold_for_random_problems(m, extra, alpha, beta, seed):
    rng = np.random.default_rng(seed)
    k = m + extra
    A = rng.standard_normal((m, k))
    b = rng.standard_normal((m, 3))
    b1, b2 = rng.standard_normal((k, 3)), rng.standard_normal((k, 3))
    sol = solve_equality_qp(A, b, b1, b2, alpha=alpha, beta=beta)
    scale = 1.0 + np.abs(b).max() + np.abs(b1).max() + np.abs(b2).max()
    # primal feasibility and stationarity Q x + c + A^T nu = 0
    assert constraint_residual(A, b, sol.x) < 1e-8 * scale * np.linalg.cond(A)
    grad = 2 * (alpha + beta) * sol.x - 2 * (alpha * b1 + beta * b2) + A.T @ sol.nu
    assert np.abs(grad).max() < 1e-8 * scale * np.linalg.cond(A) ** 2

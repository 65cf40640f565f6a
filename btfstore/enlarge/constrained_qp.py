"""The equality-constrained QP of Steinhausen et al. (Eq. 4-6) and the alternation of Algorithm 1.

For every texel p, with ``b1``, ``b2`` its values before and after
statistical synthesis,

``minimise f(x) = alpha ||x - b1||^2 + beta ||x - b2||^2  subject to  A x = b``

i.e. ``f = 1/2 x^T Q x + c^T x + C`` with ``Q = 2 (alpha + beta) I`` and
``c = -2 (alpha b1 + beta b2)`` (Eq. 5-6). ``A`` holds the rows of the sample
basis ``U_S`` that form the constraint images and ``b`` the constraint
values at p. Because the columns of ``U_S`` are orthonormal, optimising the
ABRDF ``U_S z`` is the same as optimising its component vector ``z``, so the
QP is solved in component space (k unknowns, not lights x views x channels).

The KKT system ``[[Q, A^T], [A, 0]] [x; nu] = [-c; b]`` has, for ``Q = q I``,
the closed form

``x0 = (alpha b1 + beta b2) / (alpha + beta)``,
``x = x0 - A^+ (A x0 - b)``,  ``nu = q (A A^T)^+ (A x0 - b)``,

the projection of the unconstrained optimum onto the affine set ``A x = b``.
``A`` is the same at every texel, so one SVD of ``A`` serves all positions
and the solve is two matrix products over all texels at once. With ``A`` of
full row rank this is the unique KKT point; with dependent rows (or more
constraint rows than components) ``A^+`` gives the least-squares feasible
point nearest to ``x0``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError
from cgstore.formats.progress import Progress, notify


@dataclass
class QPSolution:
    """Solution of the per-texel QP: ``x`` (k, P) and multipliers ``nu`` (m, P)."""

    x: np.ndarray
    nu: np.ndarray
    rank: int


def solve_equality_qp(
    A: np.ndarray,
    b: np.ndarray,
    b1: np.ndarray,
    b2: np.ndarray,
    *,
    alpha: float = 1.0,
    beta: float = 1.0,
    rcond: float = 1e-12,
) -> QPSolution:
    """Closed-form KKT solution of Eq. 4 at every position (columns).

    Parameters
    ----------
    A
        (m, k) constraint rows.
    b
        (m, P) constraint values per position.
    b1, b2
        (k, P) values before / after statistical synthesis.
    alpha, beta
        Non-negative weights, ``alpha + beta > 0``.
    rcond
        Singular values of ``A`` below ``rcond * max`` count as zero.

    Returns
    -------
    QPSolution

    Examples
    --------
    >>> A = np.array([[1.0, 1.0]])
    >>> sol = solve_equality_qp(A, np.array([[1.0]]), np.array([[0.0], [0.0]]),
    ...                         np.array([[2.0], [0.0]]))
    >>> sol.x.ravel().tolist()
    [1.0, 0.0]
    """
    A = np.asarray(A, np.float64)
    b = np.asarray(b, np.float64)
    b1 = np.asarray(b1, np.float64)
    b2 = np.asarray(b2, np.float64)
    if A.ndim != 2:
        raise ParameterError(f"QP: A must be (constraints, k), got shape {A.shape}")
    m, k = A.shape
    if b1.shape != b2.shape or b1.ndim != 2 or b1.shape[0] != k:
        raise ParameterError(f"QP: b1 {b1.shape} and b2 {b2.shape} must both be (k={k}, positions)")
    if b.shape != (m, b1.shape[1]):
        raise ParameterError(f"QP: b has shape {b.shape}, expected ({m}, {b1.shape[1]})")
    if alpha < 0 or beta < 0 or alpha + beta <= 0:
        raise ParameterError(f"QP: need alpha, beta >= 0 and alpha + beta > 0, got {alpha}, {beta}")
    for name, arr in (("A", A), ("b", b), ("b1", b1), ("b2", b2)):
        if not np.isfinite(arr).all():
            raise NumericalError(f"QP: {name} holds NaN or Inf")
    x0 = (alpha * b1 + beta * b2) / (alpha + beta)
    Us, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > rcond * (s[0] if s.size else 0.0)
    Us, s, Vt = Us[:, keep], s[keep], Vt[keep]
    r = A @ x0 - b
    y = (Us.T @ r) / s[:, None]
    x = x0 - Vt.T @ y
    q = 2.0 * (alpha + beta)
    nu = q * (Us @ (y / s[:, None]))
    return QPSolution(x, nu, int(keep.sum()))


def kkt_matrix(A: np.ndarray, alpha: float = 1.0, beta: float = 1.0) -> np.ndarray:
    """The (k + m) square KKT matrix ``[[Q, A^T], [A, 0]]`` of Eq. 6 (for checks)."""
    m, k = A.shape
    K = np.zeros((k + m, k + m))
    K[:k, :k] = 2.0 * (alpha + beta) * np.eye(k)
    K[:k, k:] = A.T
    K[k:, :k] = A
    return K


def constraint_residual(A: np.ndarray, b: np.ndarray, x: np.ndarray) -> float:
    """``max |A x - b|`` over all constraints and positions."""
    return float(np.max(np.abs(A @ x - b))) if b.size else 0.0


@dataclass
class AlternationResult:
    """What Algorithm 1's loop produced.

    Attributes
    ----------
    Z
        (k, H, W) after the last QP (satisfies the constraints).
    Z_first_synthesis
        (k, H, W) statistical synthesis of the texture-optimisation result
        (Table 1, column 2).
    Z_last_synthesis
        (k, H, W) the last statistical synthesis (R' of Algorithm 1).
    changes
        Relative change ``||R_new - R|| / ||R||`` per iteration (the stopping test).
    gaps
        ``||R - R'|| / ||R||`` after each QP: how far the QP result is from the
        synthesis it started from (Algorithm 1 loops "while R != R'").
    residuals
        ``max |A z - b|`` after each QP.
    converged
        Whether the change fell below ``tol``.
    synthesis_seconds, qp_seconds
        Wall time of each statistical synthesis and each QP solve [s].
    """

    Z: np.ndarray
    Z_first_synthesis: np.ndarray
    Z_last_synthesis: np.ndarray
    changes: list[float] = field(default_factory=list)
    gaps: list[float] = field(default_factory=list)
    residuals: list[float] = field(default_factory=list)
    converged: bool = False
    synthesis_seconds: list[float] = field(default_factory=list)
    qp_seconds: list[float] = field(default_factory=list)


def alternate_synthesis_and_qp(
    R: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    synthesise: Callable[[np.ndarray], np.ndarray],
    *,
    alpha: float = 1.0,
    beta: float = 1.0,
    tol: float = 1e-2,
    max_iter: int = 5,
    progress: Progress | None = None,
) -> AlternationResult:
    """Algorithm 1's loop: ``R' <- synthesise(R)``, ``R <- QP(R, R')`` until ``R`` settles.

    Parameters
    ----------
    R
        (k, H, W) texture-optimisation result.
    A
        (m, k) constraint rows; ``b`` (m, H, W) constraint images.
    synthesise
        The statistical synthesis step, (k, H, W) -> (k, H, W).
    alpha, beta
        QP weights of the values before / after synthesis.
    tol
        Stop when the relative change of ``R`` is below ``tol``.
    max_iter
        Most iterations (the paper needed two to five).
    progress
        Optional ``progress(message)`` per iteration.
    """
    k, H, W = R.shape
    if b.shape[1:] != (H, W):
        raise ParameterError(
            f"QP: constraint images are {b.shape[1]} x {b.shape[2]} texels, the synthesised "
            f"texture {H} x {W}"
        )
    bf = b.reshape(b.shape[0], -1)
    result: AlternationResult | None = None
    for it in range(max_iter):
        t0 = time.perf_counter()
        Rs = synthesise(R)
        t1 = time.perf_counter()
        sol = solve_equality_qp(A, bf, R.reshape(k, -1), Rs.reshape(k, -1), alpha=alpha, beta=beta)
        t2 = time.perf_counter()
        new = sol.x.reshape(k, H, W)
        change = float(np.linalg.norm(new - R) / max(np.linalg.norm(R), 1e-300))
        residual = constraint_residual(A, bf, sol.x)
        if result is None:
            result = AlternationResult(new, Rs, Rs)
        result.Z, result.Z_last_synthesis = new, Rs
        result.changes.append(change)
        result.gaps.append(float(np.linalg.norm(new - Rs) / max(np.linalg.norm(new), 1e-300)))
        result.synthesis_seconds.append(t1 - t0)
        result.qp_seconds.append(t2 - t1)
        result.residuals.append(residual)
        notify(
            progress,
            f"synthesis + QP iteration {it + 1}: relative change {change:.3e}, "
            f"max constraint residual {residual:.2e}",
        )
        R = new
        if change < tol:
            result.converged = True
            break
    assert result is not None
    return result

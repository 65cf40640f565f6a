"""Stable least squares for sparse reconstruction: SVD with an explicit ``rcond``, kappa reported.

``(M U)^+`` is formed from an SVD of ``M U``: singular values below
``rcond * s_max`` are dropped (and counted), and systems whose condition
number exceeds ``max_kappa`` — duplicated or nearly collinear plan rows — are
refused with a :class:`~formats.errors.NumericalError` instead of being
silently solved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from cgstore.formats.errors import NumericalError

from .sampling_plans import MAX_KAPPA, Plan

#: Default relative cut-off of singular values in the least-squares solve.
DEFAULT_RCOND = 1e-10


@dataclass
class LstsqResult:
    """A least-squares solve ``min ||A X - B||_F``.

    Attributes
    ----------
    X
        (k, m) solution.
    kappa
        ``s_max / s_min`` of ``A``.
    rank
        Singular values kept (above ``rcond * s_max``).
    residual
        ``||A X - B||_F / ||B||_F`` (0 for an all-zero ``B``).
    """

    X: np.ndarray
    kappa: float
    rank: int
    residual: float


def pseudo_inverse(
    A: np.ndarray, *, rcond: float = DEFAULT_RCOND, max_kappa: float = MAX_KAPPA, what: str = "M U"
) -> tuple[np.ndarray, float, int]:
    """``(A^+, kappa(A), rank)`` from an SVD with an explicit relative cut-off ``rcond``.

    Raises
    ------
    NumericalError
        ``kappa(A) > max_kappa`` (rank-deficient or nearly so), or ``A`` has
        fewer rows than columns.
    """
    A = np.asarray(A)
    if A.shape[0] < A.shape[1]:
        raise NumericalError(
            f"{what}: {A.shape[0]} rows cannot determine {A.shape[1]} coefficients"
        )
    W, s, Vt = np.linalg.svd(A.astype(np.float64, copy=False), full_matrices=False)
    if not np.all(np.isfinite(s)):
        raise NumericalError(f"{what}: holds NaN or Inf")
    kappa = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if not kappa <= max_kappa:
        raise NumericalError(
            f"{what}: kappa = {kappa:.3g} exceeds {max_kappa:.3g}: the plan has duplicated or "
            "nearly collinear rows and cannot determine the basis coefficients; optimise the "
            "plan (`cgstore btf plan`), add samples or lower the rank"
        )
    keep = s > rcond * s[0]
    P = (Vt[keep].T / s[keep][None, :]) @ W[:, keep].T
    return P, kappa, int(np.count_nonzero(keep))


def lstsq(
    A: np.ndarray, B: np.ndarray, *, rcond: float = DEFAULT_RCOND, max_kappa: float = MAX_KAPPA
) -> LstsqResult:
    """Stable least squares by SVD with explicit ``rcond``; kappa and residual reported.

    Examples
    --------
    >>> A = np.vander(np.linspace(0, 1, 6), 3)
    >>> r = lstsq(A, A @ np.array([[1.0], [2.0], [3.0]]))
    >>> np.round(r.X.ravel(), 8).tolist(), r.rank
    ([1.0, 2.0, 3.0], 3)
    """
    P, kappa, rank = pseudo_inverse(A, rcond=rcond, max_kappa=max_kappa)
    B64 = np.asarray(B, np.float64)
    X = P @ B64
    nb = float(np.linalg.norm(B64))
    res = float(np.linalg.norm(A @ X - B64) / nb) if nb > 0 else 0.0
    return LstsqResult(X, kappa, rank, res)


def duplicate_samples(plan: Plan) -> list[tuple[int, int]]:
    """(light, view) pairs measured more than once."""
    pairs, counts = np.unique(np.stack([plan.light, plan.view], 1), axis=0, return_counts=True)
    return [tuple(int(v) for v in p) for p in pairs[counts > 1]]

"""EM-PCA (Roweis 1997) streaming over the column blocks of a stored BTF matrix.

The model is ``B ~= C X`` with ``C`` (n rows x q) and ``X`` (q x m texels).
One iteration is one pass over the column blocks ``B_b``:

- E-step, per block: ``X_b = (C^T C)^-1 C^T B_b`` (``C`` is kept orthonormal,
  so ``X_b = C^T B_b``);
- M-step, from sums over blocks: ``C_new = (sum_b B_b X_b^T) (sum_b X_b X_b^T)^-1``.

Only the small sums (n x q and q x q, accumulated in float64) leave a block;
memory is bounded by one block plus the model. ``C`` is re-orthonormalised
(QR) after each M-step, which makes the iteration a block power (subspace)
iteration with a Rayleigh-Ritz step: the rank-k truncated SVD of the
projection ``C C^T B`` is read off the q x q matrix ``sum_b X_b X_b^T``.
``q = k + oversample`` (extra columns speed up convergence of the k wanted
ones).

Stopping rule (the stated tolerance): after pass ``i`` the rank-k residual
``e_i^2 = ||B||_F^2 - sum_{j<=k} s_j^2`` is known exactly; iteration stops
when ``(e_{i-1}^2 - e_i^2) <= tol * e_i^2`` (the squared error improves by less
than the fraction ``tol``), or after ``max_iter`` passes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formats.errors import NumericalError, where

from .matrix import BTFMatrix


@dataclass
class SVDResult:
    """A truncated SVD ``B ~= U diag(S) V`` (plus ``mean`` per row when centred).

    Attributes
    ----------
    U
        (n, k) float64, orthonormal columns (eigen-ABRDFs).
    S
        (k,) float64 singular values, descending.
    V
        (k, m) float64 unit rows (eigen-textures), or ``None`` when not requested.
    mean
        (n,) row means of a centred model, else ``None``.
    relative_error
        ``||B - U U^T B||_F / ||B||_F`` (of the centred data when centred).
    iterations
        EM iterations (0 for merging).
    passes
        Passes over the data, including the V pass.
    converged
        Whether the stopping tolerance was met (merging: always ``True``).
    history
        Relative error after each pass.
    """

    U: np.ndarray
    S: np.ndarray
    V: np.ndarray | None = None
    mean: np.ndarray | None = None
    relative_error: float = float("nan")
    iterations: int = 0
    passes: int = 0
    converged: bool = True
    history: list[float] = field(default_factory=list)
    squared_norm: float = float("nan")


def em_step(
    matrix: BTFMatrix, y0: int, y1: int, C: np.ndarray, dtype: Any = np.float64
) -> tuple[np.ndarray, np.ndarray, float]:
    """One block's share of an EM iteration.

    Returns
    -------
    tuple
        ``B_b X_b^T`` (n, q), ``X_b X_b^T`` (q, q), ``||B_b||_F^2``; all float64.
    """
    B = matrix.read(y0, y1, dtype=dtype)
    X = C.astype(dtype, copy=False).T @ B
    Y = (B @ X.T).astype(np.float64, copy=False)
    X = X.astype(np.float64, copy=False)
    norm2 = float(np.einsum("ij,ij->", B, B, dtype=np.float64))
    return Y, X @ X.T, norm2


def project_block(matrix: BTFMatrix, y0: int, y1: int, U: np.ndarray) -> np.ndarray:
    """``U^T B_b`` (k, w) float64 of one block (the V pass)."""
    return U.T @ matrix.read(y0, y1)


def residual_block(matrix: BTFMatrix, y0: int, y1: int, U: np.ndarray) -> tuple[float, float]:
    """``||B_b - U U^T B_b||_F^2`` and ``||B_b||_F^2`` of one block (float64)."""
    B = matrix.read(y0, y1)
    R = B - U @ (U.T @ B)
    return float(np.einsum("ij,ij->", R, R)), float(np.einsum("ij,ij->", B, B))


def _ritz(C: np.ndarray, G: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lam, W = np.linalg.eigh((G + G.T) / 2)
    order = np.argsort(lam)[::-1]
    lam, W = np.clip(lam[order], 0.0, None), W[:, order]
    return C @ W[:, :k], np.sqrt(lam[:k]), (lam, W)


def _orthonormal(A: np.ndarray) -> np.ndarray:
    Q, _ = np.linalg.qr(A)
    return Q


def reorthonormalise(U: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(U', S')`` with ``U' diag(S') = U diag(S)`` up to a right rotation, U' orthonormal.

    A QR of ``U`` and an SVD of the small ``R diag(S)``: removes the drift
    that products of nearly orthonormal matrices accumulate.
    """
    Q, R = np.linalg.qr(U)
    W, S2, _ = np.linalg.svd(R * S[None, :])
    return Q @ W, S2


def v_pass(matrix: BTFMatrix, U: np.ndarray, S: np.ndarray, runner: Any) -> np.ndarray:
    """``V = diag(1/S) U^T B`` (k, m) in one pass; rows of zero singular values are zero."""
    parts = runner.map(project_block, matrix, matrix.block_ranges(), U)
    P = np.concatenate(parts, axis=1)
    tiny = S <= (S[0] if S.size else 0.0) * 1e-12 + np.finfo(np.float64).tiny
    inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, S))
    return P * inv[:, None]


def empca(
    matrix: BTFMatrix,
    k: int,
    *,
    oversample: int = 10,
    max_iter: int = 30,
    tol: float = 1e-4,
    seed: int = 0,
    compute_v: bool = False,
    center: bool = False,
    scheduler: Any = None,
    compute_dtype: Any = np.float64,
    progress: Any = None,
) -> SVDResult:
    """Rank-``k`` truncated SVD of a stored BTF matrix by streaming EM-PCA.

    Parameters
    ----------
    matrix
        The stored matrix (see :class:`~btfstore.matrix.BTFMatrix`).
    k
        Components wanted; capped at ``min(n, m)`` (the result then has fewer).
    oversample
        Extra basis columns carried during the iteration.
    max_iter
        Most EM iterations (= passes over the data).
    tol
        Stop when the rank-k squared residual improves by less than this
        fraction in one pass (see the module docstring).
    seed
        Seed of the random initial basis.
    compute_v
        Also compute ``V`` (one more pass).
    center
        Fit the centred model (row means removed; one more pass for the means).
    scheduler
        ``None`` (in-process), a :class:`distributed.Client` or a runner from
        :mod:`btfstore.distributed`.
    compute_dtype
        dtype of the block products (float64 default; float32 halves the cost,
        sums are still accumulated in float64).
    progress
        Optional callable ``progress(pass_index, relative_error)``.

    Returns
    -------
    SVDResult

    Raises
    ------
    NumericalError
        A block holds NaN/Inf (the message names it) or the iteration breaks down.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from formats import store
    >>> from formats.schemas import btf
    >>> rng = np.random.default_rng(0)
    >>> refl = rng.random((3, 3, 1, 6, 5)).astype(np.float32)
    >>> p = os.path.join(tempfile.mkdtemp(), "b.h5")
    >>> with store.create(p) as st:
    ...     st.write_dataset("btf/r", btf.from_numpy(refl, [0, 1, 1], [0, 0, 2], [0, 1, 1],
    ...                      [0, 0, 2], channel=["Y"]))
    >>> res = empca(BTFMatrix(p, "btf/r", rows_per_block=2), 3, tol=1e-12, max_iter=200)
    >>> B = refl.reshape(9, 30).astype(float)
    >>> bool(np.allclose(res.S, np.linalg.svd(B, compute_uv=False)[:3]))
    True
    """
    from .distributed import get_runner
    from .matrix import row_means

    runner = get_runner(scheduler)
    n, m = matrix.shape
    k = int(min(k, n, m))
    if k < 1:
        raise ValueError(f"rank must be >= 1, got {k}")
    q = int(min(k + max(oversample, 0), n, m))
    passes = 0
    mean = None
    if center:
        mean = row_means(matrix, runner)
        matrix = matrix.with_(center=True, row_mean=mean)
        passes += 1
    ranges = matrix.block_ranges()
    rng = np.random.default_rng(seed)
    C = _orthonormal(rng.standard_normal((n, q)))
    history: list[float] = []
    prev_err2 = np.inf
    converged = False
    U = C[:, :k]
    S = np.zeros(k)
    norm2 = 0.0
    it = 0
    for it in range(1, max_iter + 1):
        Y, G, norm2 = runner.map_reduce(em_step, matrix, ranges, C, compute_dtype)
        passes += 1
        if not (np.isfinite(Y).all() and np.isfinite(G).all()):
            raise NumericalError(
                f"{where(matrix.path, matrix.group, matrix.variable)}: EM-PCA iteration {it} "
                "produced NaN/Inf (overflow in the block products?)"
            )
        U, S, (lam, W) = _ritz(C, G, k)
        err2 = max(norm2 - float(np.sum(S**2)), 0.0)
        history.append(float(np.sqrt(err2 / norm2)) if norm2 > 0 else 0.0)
        if progress is not None:
            progress(passes, history[-1])
        if norm2 == 0.0 or prev_err2 - err2 <= tol * err2:
            converged = True
            break
        prev_err2 = err2
        # M-step C = Y (X X^T)^-1 through the eigen-decomposition of X X^T; directions with no
        # energy (rank-deficient data) are refilled with fresh random vectors
        floor = lam[0] * 1e-13 if lam.size and lam[0] > 0 else 0.0
        good = lam > floor
        C_new = np.empty((n, q))
        C_new[:, good] = (Y @ W[:, good]) / lam[good]
        C_new[:, ~good] = rng.standard_normal((n, int((~good).sum())))
        C = _orthonormal(C_new)
    U, S = reorthonormalise(U, S)
    result = SVDResult(
        U=U,
        S=S,
        mean=mean,
        relative_error=history[-1] if history else 0.0,
        iterations=it,
        passes=passes,
        converged=converged,
        history=history,
        squared_norm=norm2,
    )
    if compute_v:
        result.V = v_pass(matrix, U, S, runner)
        result.passes += 1
    return result

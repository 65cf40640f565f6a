"""Error measures of BTF models: relative projection error and average ABRDF RMSE, per channel.

- Relative Frobenius projection error (Den Brok et al., sec. 4.1.1, Table 1):
  ``eps = ||U (U^T B) - B||_F / ||B||_F``.
- Average ABRDF RMSE (Steinhausen et al., Eq. 11):
  ``E = 1/n sum_i sqrt(||M_i - M~_i||^2 / m)``, ``M_i`` the i-th ABRDF (a
  column of the matrix: all (light, view) values of one texel, here of one
  channel), ``n`` the number of texels and ``m`` the length of an ABRDF.

Both are computed in one streaming pass over the column blocks, in float64.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .matrix import BTFMatrix


def _projection_block(matrix: BTFMatrix, y0: int, y1: int, U: np.ndarray) -> tuple[float, float]:
    from .empca import t_matmul

    B = matrix.read(y0, y1)
    R = U @ t_matmul(U, B) - B
    return float(np.einsum("ij,ij->", R, R)), float(np.einsum("ij,ij->", B, B))


def projection_error(matrix: BTFMatrix, U: np.ndarray, *, scheduler: Any = None) -> float:
    """``||U (U^T B) - B||_F / ||B||_F`` of a stored matrix and a basis ``U`` (n, k).

    ``U`` need not be the matrix's own basis (e.g. a cluster's eigen-ABRDFs
    projected onto a test material). Returns 0 for an all-zero matrix.
    """
    from .distributed import get_runner

    U = np.asarray(U, dtype=np.float64)
    r2, b2 = get_runner(scheduler).map_reduce(_projection_block, matrix, matrix.block_ranges(), U)
    return float(np.sqrt(r2 / b2)) if b2 > 0 else 0.0


def _rmse_block(
    matrix: BTFMatrix, y0: int, y1: int, US: np.ndarray, V: np.ndarray, mean: np.ndarray | None
) -> tuple[np.ndarray, int]:
    B = matrix.read(y0, y1)
    c0, c1 = matrix.column_range(y0, y1)
    approx = US @ V[:, c0:c1]
    if mean is not None:
        approx += mean[:, None]
    R = (B - approx) ** 2
    nc = matrix.n_channels
    # rows stack (light, view, channel): channel c is every nc-th row
    per_channel = R.reshape(-1, nc, R.shape[1]).mean(axis=0)  # (nc, w): mean over (l, v)
    return np.sqrt(per_channel).sum(axis=1), R.shape[1]


def abrdf_rmse(
    matrix: BTFMatrix,
    U: np.ndarray,
    S: np.ndarray,
    V: np.ndarray,
    *,
    mean: np.ndarray | None = None,
    scheduler: Any = None,
) -> np.ndarray:
    """Average ABRDF RMSE (Eq. 11) of the model ``U diag(S) V (+ mean)``, per channel.

    Parameters
    ----------
    matrix
        The reference (stored) matrix.
    U, S, V
        (n, k), (k,), (k, m) factors.
    mean
        Optional (n,) row mean of a centred model.

    Returns
    -------
    numpy.ndarray
        (channels,) one value per channel of the rows; an ABRDF is the
        (light, view) vector of one texel and channel.
    """
    from .distributed import get_runner

    US = np.asarray(U, dtype=np.float64) * np.asarray(S, dtype=np.float64)[None, :]
    sums, count = get_runner(scheduler).map_reduce(
        _rmse_block, matrix, matrix.block_ranges(), US, np.asarray(V, np.float64), mean
    )
    return sums / max(count, 1)

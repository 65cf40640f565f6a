"""Similarities of de Melo et al. (Eq. 1 and Eq. 2) and the plain distances they derive from.

Both equations as printed *grow* with similarity: rank by them descending.
Each is an affine, decreasing function of a plain weighted distance:

* Eq. 1 ("weighted Euclidean", GIST): with ``D`` the features per cell,
  ``S1 = sqrt(sum_c W(c) sum_f (1 - (g_q - g_x)^2)) = sqrt(D sum_c W(c) - d2)``
  where ``d2 = sum_c W(c) ||g_q(c) - g_x(c)||^2`` is the weighted squared
  Euclidean distance (clipped at 0 inside the root).
* Eq. 2 ("weighted Canberra", HOG): ``S2 = sum_c W(c) sum_i (1 - |h_q - h_x| /
  (|h_q| + |h_x|)) = D sum_c W(c) - dC`` with ``dC`` the weighted Canberra
  distance. Zero denominators are defined: ``0 / 0 -> 0`` (the term is 1).

So ranking by ``S1`` or ``S2`` descending equals ranking by ``d2`` or ``dC``
ascending (``S1`` can only tie where the clip at 0 bites, ``d2`` never), which is
what :mod:`retrieval.search` does. The weights are the *query's* matrix of
weights; the unweighted baselines use ``W = 1``. Inputs are (cells, features)
per image; databases add a leading image axis.
"""

from __future__ import annotations

import numpy as np


def _cells(query: np.ndarray, database: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = np.asarray(query, dtype=np.float64)
    x = np.asarray(database, dtype=np.float64)
    q = q.reshape(q.shape[0], -1) if q.ndim > 1 else q[:, None]
    x = x.reshape(x.shape[0], q.shape[0], -1)
    return q, x


def _weights(weights: np.ndarray | None, n_cells: int) -> np.ndarray:
    if weights is None:
        return np.ones(n_cells)
    w = np.asarray(weights, dtype=np.float64).ravel()
    if w.size != n_cells:
        raise ValueError(f"weights: expected {n_cells} cells, got {w.size}")
    return w


def weighted_sq_euclidean(
    query: np.ndarray, database: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """``sum_c W(c) ||q(c) - x(c)||^2`` for each database row; smaller = closer.

    Parameters
    ----------
    query
        (cells, ...) descriptor of the query.
    database
        (n, cells, ...) descriptors.
    weights
        (cells,) weights of the query (``None``: all ones).

    Returns
    -------
    numpy.ndarray
        (n,) float64.

    Examples
    --------
    >>> weighted_sq_euclidean(np.zeros((2, 1)), np.ones((1, 2, 1)), np.array([1.0, 0.0])).tolist()
    [1.0]
    """
    q, x = _cells(query, database)
    w = _weights(weights, q.shape[0])
    return ((x - q[None]) ** 2).sum(-1) @ w


def weighted_euclidean_similarity(
    query: np.ndarray, database: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 1 as printed: ``sqrt(sum_c W(c) sum_f (1 - (q - x)^2))``; larger = more similar."""
    q, x = _cells(query, database)
    w = _weights(weights, q.shape[0])
    inner = q.shape[1] * w.sum() - weighted_sq_euclidean(q, x, w)
    return np.sqrt(np.maximum(inner, 0.0))


def weighted_canberra(
    query: np.ndarray, database: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """``sum_c W(c) sum_i |q - x| / (|q| + |x|)`` with ``0/0 -> 0``; smaller = closer.

    Examples
    --------
    >>> weighted_canberra(np.array([[0.0, 1.0]]), np.array([[[0.0, -1.0]]])).tolist()
    [1.0]
    """
    q, x = _cells(query, database)
    w = _weights(weights, q.shape[0])
    num = np.abs(x - q[None])
    den = np.abs(x) + np.abs(q[None])
    terms = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    return terms.sum(-1) @ w


def weighted_canberra_similarity(
    query: np.ndarray, database: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 2 as printed: ``sum_c W(c) sum_i (1 - |q - x| / (|q| + |x|))``; larger = more similar."""
    q, x = _cells(query, database)
    w = _weights(weights, q.shape[0])
    return q.shape[1] * w.sum() - weighted_canberra(q, x, w)


def histogram_intersection(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """``sum_i min(q_i, x_i)`` (SP-SIFT, Lazebnik); larger = more similar."""
    from .sift_pyramid import histogram_intersection as _hi

    return _hi(np.asarray(query).ravel(), np.asarray(database).reshape(len(database), -1))


#: Plain-distance metric names of :mod:`retrieval.search` and their ranking direction.
METRICS = {"canberra": "ascending", "sqeuclidean": "ascending", "intersection": "descending"}

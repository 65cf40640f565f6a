"""The matrix of weights (Algorithm 1 of de Melo et al.) and saliency-map normalisation.

A saliency map is normalised to [0, 1]; an N x N grid is laid over it (or
over a pixel ``region`` of it); each cell's weight is the median of the map in
that cell, set to zero when it is below the threshold ``T``.
"""

from __future__ import annotations

import numpy as np
from cgstore.formats.errors import NumericalError


def normalise_map(saliency: np.ndarray) -> np.ndarray:
    """Rescale a map to [0, 1] (min -> 0, max -> 1).

    A flat map (no preference for any region) becomes all ones, so the VA
    variants of a search fall back to the unweighted ones. NaN or Inf raise
    :class:`NumericalError`.

    Examples
    --------
    >>> normalise_map(np.array([[1.0, 3.0]])).tolist()
    [[0.0, 1.0]]
    >>> normalise_map(np.full((2, 2), 7.0)).tolist()
    [[1.0, 1.0], [1.0, 1.0]]
    """
    m = np.asarray(saliency, dtype=np.float64)
    if not np.all(np.isfinite(m)):
        raise NumericalError("saliency map: contains NaN or Inf")
    lo, hi = (float(m.min()), float(m.max())) if m.size else (0.0, 0.0)
    span = hi - lo
    if span <= 1e-12 * max(1.0, abs(hi)):
        return np.ones_like(m)
    return (m - lo) / span


def grid_edges(start: int, stop: int, n: int) -> np.ndarray:
    """Integer pixel edges of ``n`` cells tiling [start, stop) as evenly as possible."""
    return np.round(np.linspace(start, stop, n + 1)).astype(np.int64)


def matrix_of_weights(
    saliency: np.ndarray,
    grid: int,
    threshold: float = 0.0,
    *,
    region: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Algorithm 1: median normalised saliency per cell, zeroed below ``threshold``.

    Parameters
    ----------
    saliency
        (H, W) saliency map (any range; normalised to [0, 1] here).
    grid
        N, the grid is N x N cells.
    threshold
        T in [0, 1]; medians ``< T`` become 0.
    region
        Pixel box ``(y0, y1, x0, x1)`` the grid tiles (default: the whole map),
        e.g. the 23 x 23 HOG cells of a 200 px image cover ``(8, 192, 8, 192)``.

    Returns
    -------
    numpy.ndarray
        (N, N) float64 weights in [0, 1], row-major cells.

    Examples
    --------
    >>> sal = np.zeros((4, 4)); sal[:2, :2] = 1.0
    >>> matrix_of_weights(sal, 2, 0.5).tolist()
    [[1.0, 0.0], [0.0, 0.0]]
    """
    if grid < 1:
        raise ValueError(f"grid must be >= 1, got {grid}")
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must be in [0, 1], got {threshold}")
    sm = normalise_map(saliency)
    y0, y1, x0, x1 = region if region is not None else (0, sm.shape[0], 0, sm.shape[1])
    sm = sm[y0:y1, x0:x1]
    if sm.shape[0] < grid or sm.shape[1] < grid:  # tiny maps: one pixel per cell at least
        import cv2

        sm = cv2.resize(
            sm, (max(grid, sm.shape[1]), max(grid, sm.shape[0])), interpolation=cv2.INTER_NEAREST
        )
    ye, xe = grid_edges(0, sm.shape[0], grid), grid_edges(0, sm.shape[1], grid)
    out = np.empty((grid, grid))
    for i in range(grid):
        for j in range(grid):
            out[i, j] = np.median(sm[ye[i] : ye[i + 1], xe[j] : xe[j + 1]])
    return apply_threshold(out, threshold)


def apply_threshold(weights: np.ndarray, threshold: float) -> np.ndarray:
    """Zero the weights below ``threshold`` (Algorithm 1, lines 7-10), keep the rest.

    Weights stored with T = 0 are the raw medians, so any threshold can be applied
    at query time: ``apply_threshold(W0, T)`` equals ``matrix_of_weights(S, N, T)``.
    """
    w = np.asarray(weights, dtype=np.float64)
    return np.where(w < threshold, 0.0, w)

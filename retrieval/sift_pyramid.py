"""Dense SIFT, a k-means visual vocabulary and Lazebnik's spatial pyramid (SP-SIFT, VA-SP-SIFT).

Dense SIFT: OpenCV's SIFT descriptor computed on grid keypoints, upright. A
16 x 16 px patch on an 8 px grid: OpenCV's descriptor window is 4 x 4 bins of
width ``3 * size / 2`` px (``SIFT_DESCR_SCL_FCTR = 3`` times the keypoint
scale ``size / 2``), so a keypoint ``size`` of ``patch / 6`` (2.67 px) makes the
4 x 4 bins of 4 px cover the 16 px patch (as ``vl_dsift`` with bin size 4).
OpenCV smooths its base layer to sigma 1.6 before computing descriptors.

Spatial pyramid (Lazebnik, Schmid & Ponce): levels 0..L-1 with 2^l x 2^l
cells; each level's histograms are normalised by the number of features and
weighted ``1 / 2^(L-1)`` (level 0) and ``1 / 2^(L-l)`` (level l >= 1), so a
3-level pyramid over 400 words has 21 x 400 = 8400 bins summing to 1.
Similarity: histogram intersection.

VA-SP-SIFT (Algorithm 2 of de Melo et al.): only the descriptors whose
keypoint falls in a cell of non-zero weight of the matrix of weights are
pooled.
"""

from __future__ import annotations

import numpy as np
from cgstore.formats.errors import NumericalError

from .imageio import as_rgb_uint8

SIFT_DEFAULTS: dict[str, object] = {
    "patch": 16,
    "step": 8,
    "words": 400,
    "levels": 3,
    "keypoint_size": 16 / 6,
}


def grid_keypoints(height: int, width: int, *, patch: int = 16, step: int = 8) -> np.ndarray:
    """(n, 2) float64 (x, y) centres of ``patch`` px patches on a ``step`` px grid.

    Examples
    --------
    >>> grid_keypoints(200, 200).shape
    (576, 2)
    """
    half = patch / 2.0
    xs = np.arange(half, width - half + 1e-9, step)
    ys = np.arange(half, height - half + 1e-9, step)
    if xs.size == 0:
        xs = np.array([width / 2.0])
    if ys.size == 0:
        ys = np.array([height / 2.0])
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    return np.stack([xx.ravel(), yy.ravel()], axis=1)


def dense_sift(
    image: np.ndarray, *, patch: int = 16, step: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Dense SIFT descriptors of an image.

    Returns
    -------
    keypoints
        (n, 2) float64 (x, y) patch centres, pixels.
    descriptors
        (n, 128) float32 SIFT descriptors (OpenCV's scaling, values 0-255).
    """
    import cv2

    gray = cv2.cvtColor(as_rgb_uint8(image), cv2.COLOR_RGB2GRAY)
    pts = grid_keypoints(gray.shape[0], gray.shape[1], patch=patch, step=step)
    kps = [cv2.KeyPoint(float(x), float(y), patch / 6.0, 0.0) for x, y in pts]
    sift = cv2.SIFT_create()
    kps_out, desc = sift.compute(gray, kps)
    if desc is None or len(kps_out) != len(kps):
        raise NumericalError(
            f"dense SIFT: OpenCV returned {0 if desc is None else len(kps_out)} of "
            f"{len(kps)} grid descriptors"
        )
    pts = np.array([kp.pt for kp in kps_out], dtype=np.float64)
    return pts, desc.astype(np.float32)


def _sq_dists(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(n, k) squared Euclidean distances through BLAS (float64)."""
    x = x.astype(np.float64, copy=False)
    c = centres.astype(np.float64, copy=False)
    d = (x * x).sum(1)[:, None] - 2.0 * (x @ c.T) + (c * c).sum(1)[None, :]
    return np.maximum(d, 0.0)


def assign_words(descriptors: np.ndarray, vocabulary: np.ndarray, block: int = 8192) -> np.ndarray:
    """Index of the nearest visual word of each descriptor, (n,) int64."""
    out = np.empty(len(descriptors), dtype=np.int64)
    for s in range(0, len(descriptors), block):
        out[s : s + block] = _sq_dists(descriptors[s : s + block], vocabulary).argmin(1)
    return out


def kmeans_vocabulary(
    descriptors: np.ndarray,
    n_words: int = 400,
    *,
    seed: int = 0,
    max_iter: int = 25,
    tol: float = 1e-4,
) -> np.ndarray:
    """A visual vocabulary by k-means (k-means++ seeding, Lloyd iterations).

    Parameters
    ----------
    descriptors
        (n, 128) training descriptors.
    n_words
        Vocabulary size (at most ``n``).
    seed
        Seed of the ``numpy.random.Generator`` used for seeding and empty clusters.
    max_iter, tol
        Iteration cap and relative decrease of the inertia at which Lloyd stops.

    Returns
    -------
    numpy.ndarray
        (n_words, 128) float32 cluster centres.
    """
    x = np.asarray(descriptors, dtype=np.float64)
    n = len(x)
    if n < n_words:
        raise ValueError(f"k-means: {n} descriptors cannot make {n_words} words")
    rng = np.random.default_rng(seed)
    centres = np.empty((n_words, x.shape[1]))
    centres[0] = x[rng.integers(n)]
    closest = _sq_dists(x, centres[:1])[:, 0]
    for k in range(1, n_words):
        total = closest.sum()
        idx = rng.choice(n, p=closest / total) if total > 0 else rng.integers(n)
        centres[k] = x[idx]
        closest = np.minimum(closest, _sq_dists(x, centres[k : k + 1])[:, 0])
    prev = np.inf
    for _ in range(max_iter):
        d = _sq_dists(x, centres)
        lab = d.argmin(1)
        inertia = d[np.arange(n), lab].sum()
        counts = np.bincount(lab, minlength=n_words)
        sums = np.zeros_like(centres)
        np.add.at(sums, lab, x)
        empty = counts == 0
        centres[~empty] = sums[~empty] / counts[~empty, None]
        if empty.any():
            centres[empty] = x[rng.choice(n, int(empty.sum()), replace=False)]
        if prev - inertia <= tol * max(prev, 1e-300) and not empty.any():
            break
        prev = inertia
    return centres.astype(np.float32)


def pyramid_weights(levels: int) -> np.ndarray:
    """Lazebnik's level weights: ``1/2^(L-1)`` for level 0, ``1/2^(L-l)`` for l >= 1.

    Examples
    --------
    >>> pyramid_weights(3).tolist()
    [0.25, 0.25, 0.5]
    """
    top = levels - 1
    return np.array(
        [1.0 / 2**top if lv == 0 else 1.0 / 2 ** (top - lv + 1) for lv in range(levels)]
    )


def pyramid_size(n_words: int, levels: int = 3) -> int:
    """Number of bins of a pyramid: ``n_words * sum_l 4^l`` (8400 for 400 words, 3 levels)."""
    return n_words * sum(4**lv for lv in range(levels))


def spatial_pyramid(
    keypoints: np.ndarray,
    words: np.ndarray,
    shape: tuple[int, int],
    n_words: int,
    levels: int = 3,
) -> np.ndarray:
    """Spatial-pyramid histogram (level-major, then cells row-major, then words).

    Zero features give the zero vector.
    """
    h, w = shape
    lw = pyramid_weights(levels)
    parts = []
    n = max(len(words), 1)
    for lv in range(levels):
        g = 2**lv
        cx = np.clip((keypoints[:, 0] / w * g).astype(np.int64), 0, g - 1)
        cy = np.clip((keypoints[:, 1] / h * g).astype(np.int64), 0, g - 1)
        cell = cy * g + cx
        hist = np.bincount(cell * n_words + words, minlength=g * g * n_words).astype(np.float64)
        parts.append(hist * (lw[lv] / n))
    return np.concatenate(parts)


def keep_salient(keypoints: np.ndarray, weights: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Boolean mask of keypoints in cells of non-zero weight (Algorithm 2, Fusion).

    ``weights`` is the (N, N) matrix of weights laid over the whole image.
    """
    n = weights.shape[0]
    h, w = shape
    from .weights import grid_edges

    cx = np.searchsorted(grid_edges(0, w, n), keypoints[:, 0], side="right") - 1
    cy = np.searchsorted(grid_edges(0, h, n), keypoints[:, 1], side="right") - 1
    cx, cy = np.clip(cx, 0, n - 1), np.clip(cy, 0, n - 1)
    return weights[cy, cx] > 0


def sp_sift(
    keypoints: np.ndarray,
    descriptors: np.ndarray,
    vocabulary: np.ndarray,
    shape: tuple[int, int],
    *,
    levels: int = 3,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """SP-SIFT of one image, or VA-SP-SIFT when ``weights`` (N x N, thresholded) is given.

    Returns
    -------
    numpy.ndarray
        (pyramid_size(words, levels),) float64 histogram.
    """
    if weights is not None:
        keep = keep_salient(keypoints, weights, shape)
        keypoints, descriptors = keypoints[keep], descriptors[keep]
    words = assign_words(descriptors, vocabulary) if len(descriptors) else np.zeros(0, np.int64)
    return spatial_pyramid(keypoints, words, shape, len(vocabulary), levels)


def histogram_intersection(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """Histogram intersection ``sum_i min(q_i, x_i)`` of a query and rows (n, d); larger = closer.

    Examples
    --------
    >>> histogram_intersection(np.array([0.5, 0.5]), np.array([[1.0, 0.0], [0.2, 0.8]])).tolist()
    [0.5, 0.7]
    """
    return np.minimum(np.asarray(query)[None, :], np.asarray(database)).sum(axis=1)

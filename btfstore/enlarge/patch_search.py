"""Nearest-neighbourhood search for texture optimisation: PCA-reduced patches in a k-d tree.

A neighbourhood (patch) of an image ``F`` (channel, H, W) at top-left corner
``(y, x)`` is the vector ``F[:, y:y+n, x:x+n]`` flattened in (channel, dy,
dx) order, ``D = channel * n * n`` values (thousands for a BTF: 64
components x 8 x 8). The search projects every patch onto the leading
principal directions of the exemplar's patches (fitted on a random subset)
and finds the exact nearest neighbour of the projections with
:class:`scipy.spatial.cKDTree`. Projections are computed as a sum over the
``n * n`` offsets of a matrix product, so no (patches x D) matrix of all
patches is ever formed. With ``n_components=None`` nothing is discarded and
the result is the exact nearest neighbour in the full space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError


def patch_corners(height: int, width: int, n: int, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Top-left corners (flattened y and x) of ``n`` x ``n`` patches every ``step`` texels.

    The last row and column of patches is always included, so the patches
    cover every texel.

    Examples
    --------
    >>> ys, xs = patch_corners(5, 4, 2, step=2)
    >>> sorted(set(ys.tolist())), sorted(set(xs.tolist()))
    ([0, 2, 3], [0, 2])
    """
    if n > height or n > width:
        raise ParameterError(f"patch size {n} exceeds the image of {height} x {width} texels")
    gy = np.unique(np.r_[np.arange(0, height - n + 1, step), height - n])
    gx = np.unique(np.r_[np.arange(0, width - n + 1, step), width - n])
    yy, xx = np.meshgrid(gy, gx, indexing="ij")
    return yy.ravel(), xx.ravel()


def patch_vectors(image: np.ndarray, ys: np.ndarray, xs: np.ndarray, n: int) -> np.ndarray:
    """Full patch vectors (patches, channel * n * n) at corners ``(ys, xs)``."""
    dy, dx = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    rows = ys[:, None, None] + dy[None]
    cols = xs[:, None, None] + dx[None]
    block = image[:, rows, cols]  # (channel, P, n, n)
    return np.ascontiguousarray(np.moveaxis(block, 1, 0).reshape(len(ys), -1))


def brute_force_nearest(queries: np.ndarray, data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact nearest row of ``data`` for every row of ``queries`` (index, distance), by GEMM."""
    q2 = np.einsum("ij,ij->i", queries, queries)[:, None]
    d2 = np.einsum("ij,ij->i", data, data)[None, :]
    dist2 = np.maximum(q2 + d2 - 2.0 * queries @ data.T, 0.0)
    idx = np.argmin(dist2, axis=1)
    return idx, np.sqrt(dist2[np.arange(len(idx)), idx])


def leading_directions(X: np.ndarray, r: int) -> np.ndarray:
    """Leading ``r`` right singular vectors (r, D) of ``X`` (s, D), from one symmetric
    eigendecomposition of the smaller Gram matrix."""
    from scipy.linalg import eigh

    r = int(min(r, *X.shape))
    G = X.T @ X if X.shape[1] <= X.shape[0] else X @ X.T
    w, vec = eigh(G, subset_by_index=[G.shape[0] - r, G.shape[0] - 1])
    if X.shape[1] <= X.shape[0]:
        return vec[:, ::-1].T
    w, vec = w[::-1], vec[:, ::-1]
    keep = w > w[0] * 1e-12 if w.size and w[0] > 0 else np.zeros(r, bool)
    if not keep.any():  # all patches identical (or one patch): any direction will do
        return np.eye(1, X.shape[1])
    out = vec[:, keep].T @ X
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out


@dataclass
class PatchProjection:
    """Mean and principal directions of patches, as images of (component, channel, n, n)."""

    mean: np.ndarray
    basis: np.ndarray
    n: int

    @classmethod
    def fit(
        cls,
        image: np.ndarray,
        n: int,
        n_components: int | None,
        *,
        max_samples: int = 800,
        seed: int = 0,
    ) -> PatchProjection:
        """PCA of (a random subset of) the ``n`` x ``n`` patches of ``image``.

        ``n_components=None`` keeps an orthonormal basis of the whole space
        (exact search).
        """
        ch, h, w = image.shape
        dim = ch * n * n
        ys, xs = patch_corners(h, w, n)
        if n_components is None:
            mean = np.zeros(dim)
            return cls(mean.reshape(ch, n, n), np.eye(dim).reshape(dim, ch, n, n), n)
        rng = np.random.default_rng(seed)
        if ys.size > max_samples:
            pick = rng.choice(ys.size, size=max_samples, replace=False)
            ys, xs = ys[pick], xs[pick]
        X = patch_vectors(image, ys, xs, n)
        mean = X.mean(axis=0)
        vt = leading_directions(X - mean, int(n_components))
        r = vt.shape[0]
        return cls(mean.reshape(ch, n, n), vt.reshape(r, ch, n, n), n)

    @property
    def n_components(self) -> int:
        return int(self.basis.shape[0])

    def project(self, image: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """Projections (patches, component) of the patches of ``image`` at ``(ys, xs)``."""
        n = self.n
        out = np.zeros((len(ys), self.n_components))
        for dy in range(n):
            for dx in range(n):
                pix = image[:, ys + dy, xs + dx]  # (channel, P)
                centred = pix - self.mean[:, dy, dx][:, None]
                out += centred.T @ self.basis[:, :, dy, dx].T
        return out


class PatchIndex:
    """Exact nearest neighbours of PCA-projected exemplar patches (every corner, step 1).

    Parameters
    ----------
    exemplar
        (channel, h, w) feature image (already weighted per channel).
    n
        Patch size.
    n_components
        Principal directions kept (``None``: all, exact search in full space).
    seed
        Seed of the subset used to fit the PCA.
    workers
        Threads of the k-d tree queries (-1: all cores).

    Examples
    --------
    >>> img = np.random.default_rng(0).random((2, 10, 10))
    >>> index = PatchIndex(img, 3, 6)
    >>> ys, xs = np.array([4]), np.array([5])
    >>> qy, qx, _ = index.query(img, ys, xs)
    >>> int(qy[0]), int(qx[0])
    (4, 5)
    """

    def __init__(
        self,
        exemplar: np.ndarray,
        n: int,
        n_components: int | None = 32,
        *,
        seed: int = 0,
        workers: int = -1,
    ) -> None:
        from scipy.spatial import cKDTree

        if not np.isfinite(exemplar).all():
            raise NumericalError("patch search: the exemplar holds NaN or Inf")
        self.n = int(n)
        self.shape = exemplar.shape
        self.ys, self.xs = patch_corners(exemplar.shape[1], exemplar.shape[2], self.n)
        self.projection = PatchProjection.fit(exemplar, self.n, n_components, seed=seed)
        self.points = self.projection.project(exemplar, self.ys, self.xs)
        self.tree = cKDTree(self.points)
        self.workers = workers

    def query(
        self, image: np.ndarray, ys: np.ndarray, xs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest exemplar patch corner ``(qy, qx)`` and projected distance per query patch."""
        if image.shape[0] != self.shape[0]:
            raise ParameterError(
                f"patch search: query image has {image.shape[0]} channels, the exemplar "
                f"{self.shape[0]}"
            )
        q = self.projection.project(image, ys, xs)
        if not np.isfinite(q).all():
            raise NumericalError("patch search: the query image holds NaN or Inf")
        dist, idx = self.tree.query(q, k=1, workers=self.workers)
        return self.ys[idx], self.xs[idx], dist

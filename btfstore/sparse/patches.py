"""Apparent BTFs (ABTFs): p x p spatial patches of a BTF as matrix columns, and blending them back.

Den Brok et al. (sec. 3.3) model stacks of neighbouring ABRDFs. Here a patch
grid is every patch whose top-left texel lies on a lattice of step
``stride``: ``stride = p`` gives the non-overlapping patches used for fitting
(the paper's "maximally without overlap"), ``stride = 1`` every patch, used
for projection and reconstruction. Patches do not wrap around the borders.

A patch column stacks ``(direction, py, px)`` in C order (the ``btf_basis``
row order for one channel: ``(light, view, channel, py, px)``), so row
``d * p**2 + py * p + px`` holds direction ``d`` at offset ``(py, px)``. The
measurement matrix of the paper, ``1_{p^2} (x) M``, then selects the
``p**2`` consecutive rows of each measured direction.

Blending (sec. 4.1.2): a texel's value is the mean over every patch of the
grid that covers it, all patches weighted equally.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PatchGrid:
    """The patches of a ``ny x nx`` texel image on a lattice.

    Parameters
    ----------
    ny, nx
        Texels of the image.
    p
        Patch size (side, texels); ``1`` gives ABRDFs.
    stride
        Step between patch origins; ``p`` = no overlap, ``1`` = all patches.
    """

    ny: int
    nx: int
    p: int
    stride: int

    def __post_init__(self) -> None:
        if self.p < 1 or self.stride < 1:
            raise ValueError(f"patch size and stride must be >= 1, got {self.p}, {self.stride}")
        if self.p > self.ny or self.p > self.nx:
            raise ValueError(
                f"patch size {self.p} does not fit an image of {self.ny} x {self.nx} texels"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """(gy, gx): patch origins along y and x."""
        return (
            (self.ny - self.p) // self.stride + 1,
            (self.nx - self.p) // self.stride + 1,
        )

    @property
    def count(self) -> int:
        """Number of patches."""
        gy, gx = self.shape
        return gy * gx

    def origins(self) -> np.ndarray:
        """(count, 2) top-left texels ``(y, x)`` of the patches, row by row."""
        gy, gx = self.shape
        yy, xx = np.meshgrid(
            np.arange(gy) * self.stride, np.arange(gx) * self.stride, indexing="ij"
        )
        return np.stack([yy.ravel(), xx.ravel()], axis=1)

    def coverage(self) -> np.ndarray:
        """(ny, nx) number of patches covering each texel (0 where none does)."""
        gy, gx = self.shape
        s, p = self.stride, self.p
        cov = np.zeros((self.ny, self.nx), np.float64)
        for py in range(p):
            for px in range(p):
                cov[py : py + s * (gy - 1) + 1 : s, px : px + s * (gx - 1) + 1 : s] += 1.0
        return cov


def extract_patches(images: np.ndarray, grid: PatchGrid) -> np.ndarray:
    """Patch columns of a stack of images.

    Parameters
    ----------
    images
        (n, ny, nx) values, ``n`` directions (one channel).
    grid
        The patches to take.

    Returns
    -------
    numpy.ndarray
        (n * p**2, grid.count) columns, rows stacking ``(direction, py, px)``.

    Examples
    --------
    >>> a = np.arange(2 * 4 * 4.0).reshape(2, 4, 4)
    >>> extract_patches(a, PatchGrid(4, 4, 2, 2)).shape
    (8, 4)
    >>> extract_patches(a, PatchGrid(4, 4, 2, 2))[:4, 0].tolist()
    [0.0, 1.0, 4.0, 5.0]
    """
    from numpy.lib.stride_tricks import sliding_window_view

    n, ny, nx = images.shape
    if (ny, nx) != (grid.ny, grid.nx):
        raise ValueError(f"images are {ny} x {nx}, the patch grid is for {grid.ny} x {grid.nx}")
    p, s = grid.p, grid.stride
    gy, gx = grid.shape
    win = sliding_window_view(images, (p, p), axis=(1, 2))  # (n, ny-p+1, nx-p+1, p, p)
    win = win[:, : s * (gy - 1) + 1 : s, : s * (gx - 1) + 1 : s]  # (n, gy, gx, p, p)
    return np.ascontiguousarray(win.transpose(0, 3, 4, 1, 2)).reshape(n * p * p, gy * gx)


def blend_patches(columns: np.ndarray, grid: PatchGrid, *, fill: float = np.nan) -> np.ndarray:
    """Blend patch columns back into images, every covering patch weighted equally.

    Parameters
    ----------
    columns
        (n * p**2, grid.count) patch columns (rows ``(direction, py, px)``).
    grid
        The patches the columns belong to.
    fill
        Value of texels no patch covers (only with ``stride > p``).

    Returns
    -------
    numpy.ndarray
        (n, ny, nx) float64 images.

    Examples
    --------
    >>> a = np.random.default_rng(0).random((3, 5, 6))
    >>> g = PatchGrid(5, 6, 3, 1)
    >>> bool(np.allclose(blend_patches(extract_patches(a, g), g), a))
    True
    """
    p, s = grid.p, grid.stride
    gy, gx = grid.shape
    n = columns.shape[0] // (p * p)
    if columns.shape != (n * p * p, gy * gx):
        raise ValueError(
            f"expected ({n * p * p}, {gy * gx}) patch columns for the grid, found {columns.shape}"
        )
    c = columns.reshape(n, p, p, gy, gx)
    out = np.zeros((n, grid.ny, grid.nx), np.float64)
    for py in range(p):
        for px in range(p):
            out[:, py : py + s * (gy - 1) + 1 : s, px : px + s * (gx - 1) + 1 : s] += c[:, py, px]
    cov = grid.coverage()
    with np.errstate(invalid="ignore", divide="ignore"):
        out /= cov[None]
    if np.any(cov == 0):
        out[:, cov == 0] = fill
    return out


def halo_rows(y0: int, y1: int, ny: int, p: int) -> tuple[int, int]:
    """Texel rows to read so that every patch covering rows ``y0:y1`` lies inside them."""
    return max(0, y0 - (p - 1)), min(ny, y1 + (p - 1))

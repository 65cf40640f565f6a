"""Felzenszwalb HOG (31 features per 8 x 8 cell) and NHOG = HOG - mean(HOG).

The 31 features of a cell are 18 contrast-sensitive orientation bins, 9
contrast-insensitive bins and 4 texture (gradient-energy) features, each
normalised by the four 2 x 2-cell blocks around it and truncated at 0.2
(Felzenszwalb et al., TPAMI 2010, as in voc-release ``features.cc``).

Cell grids (:data:`HOG_GRIDS`). ``"voc"``: voc-release / dlib / ``pyfhog``:
an H x W image has ``round(H / cell)`` x ``round(W / cell)`` histogram cells
and the border cells are dropped, so 200 x 200 gives 23 x 23 = 529 cells
(16 399 dims); cell (r, c) covers pixels ``[(r + 1) cell, (r + 2) cell)``.
``"vlfeat"``: VLFeat ``vl_hog`` (UoCTTI variant, the paper's MATLAB
reference) keeps every one of the ``round(side / cell)`` cells: 25 x 25 = 625
at 200 px, de Melo et al.'s 625 cells (19 375 dims); cell (r, c) covers
``[r cell, (r + 1) cell)``. cgstore computes it as the voc features of the
image edge-replicated by one cell on each side, so the grid and the 31
features are vl_hog's while the border cells' block normalisation is
voc-release's (not bit-identical to vl_hog there). The matrix of weights of
VA-NHOG is computed over the pixels the cells cover (:func:`hog_weight_region`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .imageio import as_rgb_uint8

#: Number of features per HOG cell.
FHOG_BINS = 31
#: HOG cell-grid conventions: voc-release (border dropped) and VLFeat vl_hog (all cells).
HOG_GRIDS = ("voc", "vlfeat")

_DIRS = np.array(
    [
        [1.0000, 0.0000],
        [0.9397, 0.3420],
        [0.7660, 0.6428],
        [0.500, 0.8660],
        [0.1736, 0.9848],
        [-0.1736, 0.9848],
        [-0.5000, 0.8660],
        [-0.7660, 0.6428],
        [-0.9397, 0.3420],
    ]
)


def _check_grid(grid: str) -> None:
    if grid not in HOG_GRIDS:
        raise ValueError(f"unknown HOG grid {grid!r}; expected one of {', '.join(HOG_GRIDS)}")


def hog_grid(height: int, width: int, cell_size: int = 8, grid: str = "voc") -> tuple[int, int]:
    """(rows, cols) of HOG cells: ``round(side / cell) - 2`` (``"voc"``) or ``round(side / cell)``.

    Examples
    --------
    >>> hog_grid(200, 200), hog_grid(200, 200, grid="vlfeat")
    ((23, 23), (25, 25))
    """
    _check_grid(grid)
    drop = 2 if grid == "voc" else 0
    return (
        max(int(height / cell_size + 0.5) - drop, 0),
        max(int(width / cell_size + 0.5) - drop, 0),
    )


def hog_weight_region(
    height: int, width: int, cell_size: int = 8, grid: str = "voc"
) -> tuple[int, int, int, int]:
    """Pixel box ``(y0, y1, x0, x1)`` covered by the HOG cells (for the matrix of weights)."""
    r, c = hog_grid(height, width, cell_size, grid)
    off = cell_size if grid == "voc" else 0
    return off, off + cell_size * r, off, off + cell_size * c


@njit(cache=True)
def _fhog_kernel(img: np.ndarray, cell: int, dirs: np.ndarray) -> np.ndarray:
    h, w = img.shape[0], img.shape[1]
    nch = img.shape[2]
    cr = int(h / cell + 0.5)
    cc = int(w / cell + 0.5)
    hr, hc = max(cr - 2, 0), max(cc - 2, 0)
    out = np.zeros((hr, hc, 31))
    if hr == 0 or hc == 0:
        return out
    hist = np.zeros((cr, cc, 18))
    vis_r, vis_c = cr * cell, cc * cell
    for y in range(1, vis_r - 1):
        for x in range(1, vis_c - 1):
            r = min(y, h - 2)
            c = min(x, w - 2)
            best_len = -1.0
            gx = 0.0
            gy = 0.0
            for ch in range(nch):
                dx = float(img[r, c + 1, ch]) - float(img[r, c - 1, ch])
                dy = float(img[r + 1, c, ch]) - float(img[r - 1, c, ch])
                ln = dx * dx + dy * dy
                if ln > best_len:
                    best_len = ln
                    gx = dx
                    gy = dy
            v = np.sqrt(best_len)
            best_dot = 0.0
            best_o = 0
            for o in range(9):
                dot = dirs[o, 0] * gx + dirs[o, 1] * gy
                if dot > best_dot:
                    best_dot = dot
                    best_o = o
                elif -dot > best_dot:
                    best_dot = -dot
                    best_o = o + 9
            xp = (x + 0.5) / cell - 0.5
            yp = (y + 0.5) / cell - 0.5
            ixp = int(np.floor(xp))
            iyp = int(np.floor(yp))
            vx0 = xp - ixp
            vy0 = yp - iyp
            vx1 = 1.0 - vx0
            vy1 = 1.0 - vy0
            if ixp >= 0 and iyp >= 0:
                hist[iyp, ixp, best_o] += vy1 * vx1 * v
            if iyp + 1 < cr and ixp >= 0:
                hist[iyp + 1, ixp, best_o] += vy0 * vx1 * v
            if iyp >= 0 and ixp + 1 < cc:
                hist[iyp, ixp + 1, best_o] += vy1 * vx0 * v
            if ixp + 1 < cc and iyp + 1 < cr:
                hist[iyp + 1, ixp + 1, best_o] += vy0 * vx0 * v
    norm = np.zeros((cr, cc))
    for r in range(cr):
        for c in range(cc):
            s = 0.0
            for o in range(9):
                t = hist[r, c, o] + hist[r, c, o + 9]
                s += t * t
            norm[r, c] = s
    eps = 0.0001
    for y in range(hr):
        for x in range(hc):
            n1 = 1.0 / np.sqrt(
                norm[y + 1, x + 1]
                + norm[y + 1, x + 2]
                + norm[y + 2, x + 1]
                + norm[y + 2, x + 2]
                + eps
            )
            n2 = 1.0 / np.sqrt(
                norm[y, x + 1] + norm[y, x + 2] + norm[y + 1, x + 1] + norm[y + 1, x + 2] + eps
            )
            n3 = 1.0 / np.sqrt(
                norm[y + 1, x] + norm[y + 1, x + 1] + norm[y + 2, x] + norm[y + 2, x + 1] + eps
            )
            n4 = 1.0 / np.sqrt(
                norm[y, x] + norm[y, x + 1] + norm[y + 1, x] + norm[y + 1, x + 1] + eps
            )
            t1 = 0.0
            t2 = 0.0
            t3 = 0.0
            t4 = 0.0
            for o in range(18):
                hv = hist[y + 1, x + 1, o]
                h1 = min(hv * n1, 0.2)
                h2 = min(hv * n2, 0.2)
                h3 = min(hv * n3, 0.2)
                h4 = min(hv * n4, 0.2)
                out[y, x, o] = 0.5 * (h1 + h2 + h3 + h4)
                t1 += h1
                t2 += h2
                t3 += h3
                t4 += h4
            for o in range(9):
                sm = hist[y + 1, x + 1, o] + hist[y + 1, x + 1, o + 9]
                h1 = min(sm * n1, 0.2)
                h2 = min(sm * n2, 0.2)
                h3 = min(sm * n3, 0.2)
                h4 = min(sm * n4, 0.2)
                out[y, x, o + 18] = 0.5 * (h1 + h2 + h3 + h4)
            out[y, x, 27] = 0.2357 * t1
            out[y, x, 28] = 0.2357 * t2
            out[y, x, 29] = 0.2357 * t3
            out[y, x, 30] = 0.2357 * t4
    return out


def fhog(image: np.ndarray, cell_size: int = 8, grid: str = "voc") -> np.ndarray:
    """Felzenszwalb HOG of an RGB (or grey) image.

    The gradient of each pixel is the one of the colour channel with the largest
    magnitude; orientations snap to 18 directions; votes are bilinearly
    interpolated into the cells; truncation at 0.2.

    Parameters
    ----------
    image
        (H, W[, 3]) image, intensities 0-255 (``uint8``) or float in [0, 1].
    cell_size
        Cell side, pixels (8).
    grid
        ``"voc"`` (border cells dropped) or ``"vlfeat"`` (every cell, vl_hog's grid).

    Returns
    -------
    numpy.ndarray
        (rows, cols, 31) float64 with rows, cols from :func:`hog_grid`.

    Examples
    --------
    >>> fhog(np.zeros((200, 200, 3), np.uint8)).shape
    (23, 23, 31)
    >>> fhog(np.zeros((200, 200, 3), np.uint8), grid="vlfeat").shape
    (25, 25, 31)
    """
    _check_grid(grid)
    img = as_rgb_uint8(image)
    c = int(cell_size)
    if grid == "vlfeat":
        img = np.pad(img, ((c, c), (c, c), (0, 0)), mode="edge")
        rows, cols = hog_grid(image.shape[0], image.shape[1], c, grid)
        return _fhog_kernel(img, c, _DIRS)[:rows, :cols]
    return _fhog_kernel(img, c, _DIRS)


def nhog(hog: np.ndarray) -> np.ndarray:
    """NHOG: the HOG vector minus its mean over all cells and bins (de Melo et al. 4.2).

    Examples
    --------
    >>> nhog(np.array([[1.0, 3.0]])).tolist()
    [[-1.0, 1.0]]
    """
    h = np.asarray(hog, dtype=np.float64)
    return h - h.mean()

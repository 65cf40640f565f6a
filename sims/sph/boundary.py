"""Wall boundaries as particles (Akinci et al. 2012, "Versatile rigid-fluid coupling").

Walls are layers of static particles of phase ``solid``. Each carries a
volume ``V_b = 1 / sum_b' W(r_bb', h_F)`` over the wall particles around it,
so an unevenly sampled wall still contributes the right density
(``rho0_i V_b W``) and pressure force (``-rho0_i V_b p_i / rho_i^2 grad W``) to
a fluid particle near it (:mod:`sims.sph.forces`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .grid import build_neighbours, min_image
from .kernels import cubic_sigma, w_cubic
from .state import SOLID


@njit(cache=True, parallel=True)
def _volumes(x, box, start, index, phase, h, sigma, out):
    for i in prange(x.shape[0]):
        out[i] = 0.0
        if phase[i] != SOLID:
            continue
        acc = 0.0
        for s in range(start[i], start[i + 1]):
            j = index[s]
            if phase[j] != SOLID:
                continue
            r2 = 0.0
            for k in range(3):
                d = min_image(x[i, k] - x[j, k], box[k])
                r2 += d * d
            acc += w_cubic(math.sqrt(r2), h, sigma)
        out[i] = 1.0 / acc if acc > 0.0 else 0.0


def boundary_volumes(
    x: np.ndarray, phase: np.ndarray, h: float, dim: int, box: np.ndarray | None = None
) -> np.ndarray:
    """Akinci volumes (m^dim) of the wall particles of ``x`` (n, 3); 0 for the others."""
    box = np.zeros(3) if box is None else np.asarray(box, np.float64)
    nb = build_neighbours(x, h, box)
    out = np.empty(len(x))
    _volumes(x, box, nb.start, nb.index, np.asarray(phase, np.int8), h, cubic_sigma(h, dim), out)
    return out


def box_walls(
    lo: np.ndarray, hi: np.ndarray, spacing: float, layers: int, dim: int, open_top: bool = True
) -> np.ndarray:
    """Wall particles (m, 3) lining a box ``lo``..``hi`` (m) on the outside.

    Fluid sits on the lattice ``lo + (i + 1/2) spacing``, ``0 <= i < n``; the
    walls continue that lattice for ``layers`` cells past each face, so fluid
    keeps one spacing from the wall. ``dim`` 2 lines the x-z plane (y = 0),
    1 the x axis (two end caps). The top (+z) stays open when ``open_top``.

    Examples
    --------
    >>> len(box_walls([0, 0, 0], [1, 0, 1], 0.25, 1, 2))
    14
    """
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    axes = {1: [0], 2: [0, 2], 3: [0, 1, 2]}[dim]
    ns = [int(round((hi[k] - lo[k]) / spacing)) for k in axes]
    top = ns[-1] if (open_top and dim > 1) else ns[-1] + layers
    ranges = [np.arange(-layers, n + layers) for n in ns[:-1]] + [np.arange(-layers, top)]
    mesh = np.meshgrid(*ranges, indexing="ij")
    idx = np.stack([m.ravel() for m in mesh], axis=1)
    inside = np.all((idx >= 0) & (idx < np.array(ns)), axis=1)
    idx = idx[~inside]
    x = np.zeros((len(idx), 3))
    for a, k in enumerate(axes):
        x[:, k] = lo[k] + (idx[:, a] + 0.5) * spacing
    return x

"""Uniform-grid neighbour search, rebuilt from scratch every step by counting sort.

Each step the particles are binned into cubic cells of edge >= the search
radius (counting sort: histogram, prefix sum, scatter), then every
particle scans the 3^d surrounding cells and the neighbours within the radius are
written into a compressed sparse row list (``start[i]:start[i+1]`` into
``index``). Building the list once per step and reusing it in the density,
heat and force passes keeps the (dominant) search cost to one pass.

Axes may be periodic (``box[k] > 0``, the period in m); distances then follow
the minimum-image convention (:func:`min_image`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cgstore.formats.errors import NumericalError
from numba import njit, prange

#: Refuse grids with more cells than this (a particle has flown far away).
MAX_CELLS = 1 << 27
#: Cells per search radius. Cells of edge radius / 2 and a 5^3 stencil test
#: ~40 % fewer candidate pairs than radius-sized cells and a 3^3 stencil, but
#: at ~1 particle per small cell the per-cell loop costs more than the pairs
#: saved: the 3-D dam break (60k fluid + 68k wall particles) builds its lists in
#: 0.040 s with reach 1 against 0.058 s with reach 2 (one thread), 2-D 20 % faster.
REACH = 1


@dataclass
class Neighbours:
    """Neighbour lists in CSR form.

    Attributes
    ----------
    start
        (n + 1,) int64 offsets into ``index``.
    index
        (m,) int32 neighbour indices (the particle itself included).
    radius
        Search radius, m.
    """

    start: np.ndarray
    index: np.ndarray
    radius: float


@njit(cache=True, inline="always")
def min_image(d: float, box: float) -> float:
    """Minimum-image component of a separation ``d`` on an axis of period ``box`` (0: none)."""
    if box > 0.0:
        return d - box * np.floor(d / box + 0.5)
    return d


@njit(cache=True, inline="always")
def _axis_cell(v, origin, cell, ncell, box):
    if box > 0.0:
        v = v - box * np.floor((v - origin) / box)
    ck = int(np.floor((v - origin) / cell))
    if ck < 0:
        return 0
    if ck >= ncell:
        return ncell - 1
    return ck


@njit(cache=True)
def _cell_of(x, origin, cell, ncell, box):
    n = x.shape[0]
    cid = np.empty(n, np.int64)
    for i in range(n):
        c0 = _axis_cell(x[i, 0], origin[0], cell[0], ncell[0], box[0])
        c1 = _axis_cell(x[i, 1], origin[1], cell[1], ncell[1], box[1])
        c2 = _axis_cell(x[i, 2], origin[2], cell[2], ncell[2], box[2])
        cid[i] = (c2 * ncell[1] + c1) * ncell[0] + c0
    return cid


@njit(cache=True)
def _gather_rows(x, order, origin, box):
    """``x[order]`` for an (n, 3) array, periodic axes (``box > 0``) wrapped into the box."""
    out = np.empty((order.shape[0], 3))
    for s in range(order.shape[0]):
        j = order[s]
        for k in range(3):
            v = x[j, k]
            if box[k] > 0.0:
                v = v - box[k] * np.floor((v - origin[k]) / box[k])
            out[s, k] = v
    return out


@njit(cache=True)
def _counting_sort(cid, ncells):
    """Stable counting sort of particles by cell: (cell_start (ncells+1,), order (n,))."""
    n = cid.shape[0]
    counts = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        counts[cid[i] + 1] += 1
    for c in range(ncells):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    order = np.empty(n, np.int32)
    for i in range(n):
        c = cid[i]
        order[fill[c]] = i
        fill[c] += 1
    return counts, order


@njit(cache=True, parallel=True)
def _scan(x, cid, cell_start, order, ncell, box, radius, start, index, count_only, active, reach):
    n = x.shape[0]
    r2max = radius * radius
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    for i in prange(n):
        if not active[i]:
            if count_only:
                start[i + 1] = 0
            continue
        c = cid[i]
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // (nx * ny)
        m = 0 if count_only else start[i]
        for dz in range(-reach, reach + 1):
            z = cz + dz
            if box[2] > 0.0:
                z = (z + nz) % nz
            elif z < 0 or z >= nz:
                continue
            for dy in range(-reach, reach + 1):
                y = cy + dy
                if box[1] > 0.0:
                    y = (y + ny) % ny
                elif y < 0 or y >= ny:
                    continue
                for dx in range(-reach, reach + 1):
                    xx = cx + dx
                    if box[0] > 0.0:
                        xx = (xx + nx) % nx
                    elif xx < 0 or xx >= nx:
                        continue
                    cc = (z * ny + y) * nx + xx
                    for s in range(cell_start[cc], cell_start[cc + 1]):
                        j = order[s]
                        r2 = 0.0
                        for k in range(3):
                            d = min_image(x[i, k] - x[j, k], box[k])
                            r2 += d * d
                        if r2 < r2max:
                            if not count_only:
                                index[m] = j
                            m += 1
        if count_only:
            start[i + 1] = m


@njit(cache=True, inline="always")
def _gap(xi, lo_edge, d, edge):
    """Distance along one axis from ``xi`` (in cell coordinates' frame) to the cell ``d`` away.

    ``lo_edge`` is the particle's own cell's lower face; 0 for ``d == 0``.
    """
    if d < 0:
        g = xi - (lo_edge + (d + 1) * edge)
    elif d > 0:
        g = lo_edge + d * edge - xi
    else:
        return 0.0
    return g if g > 0.0 else 0.0


@njit(cache=True, inline="always")
def _wrap(c, nc, box, xi):
    """Cell index ``c`` on an axis of ``nc`` cells (-1: outside a non-periodic axis) and
    ``xi`` shifted by the period when the index wrapped."""
    if box > 0.0:
        if c < 0:
            return c + nc, xi + box
        if c >= nc:
            return c - nc, xi - box
        return c, xi
    if c < 0 or c >= nc:
        return -1, xi
    return c, xi


@njit(cache=True, parallel=True)
def _scan_capped(
    x, xs, cid, cell_start, order, origin, cell, ncell, box, radius, cap, buf, counts, active, reach
):
    """One pass into a fixed (n, cap) buffer; counts may exceed cap (then the caller redoes).

    A neighbour cell is skipped when its nearest face is beyond the radius (the
    particle's distance to it along each axis, summed in squares): the same lists
    in the same order as testing every particle of the 3^d cells, ~25 % fewer tests.
    """
    n = x.shape[0]
    r2max = radius * radius
    # a cell is skipped only when clearly beyond (rounding never drops a neighbour)
    r2cell = r2max * (1.0 + 1e-9)
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    # particles in cell order: neighbours of consecutive particles stay in cache
    for t in prange(n):
        i = order[t]
        counts[i] = 0
        if not active[i]:
            continue
        c = cid[i]
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // (nx * ny)
        m = 0
        # xs: positions in cell order, periodic axes wrapped into the box
        xi0 = xs[t, 0]
        xi1 = xs[t, 1]
        xi2 = xs[t, 2]
        u0 = xi0 - origin[0]
        u1 = xi1 - origin[1]
        u2 = xi2 - origin[2]
        for dz in range(-reach, reach + 1):
            z, e2 = _wrap(cz + dz, nz, box[2], xi2)
            if z < 0:
                continue
            gz = _gap(u2, cz * cell[2], dz, cell[2])
            gz2 = gz * gz
            if gz2 >= r2cell:
                continue
            for dy in range(-reach, reach + 1):
                y, e1 = _wrap(cy + dy, ny, box[1], xi1)
                if y < 0:
                    continue
                gy = _gap(u1, cy * cell[1], dy, cell[1])
                gyz2 = gz2 + gy * gy
                if gyz2 >= r2cell:
                    continue
                row = (z * ny + y) * nx
                for dx in range(-reach, reach + 1):
                    xx, e0 = _wrap(cx + dx, nx, box[0], xi0)
                    if xx < 0:
                        continue
                    gx = _gap(u0, cx * cell[0], dx, cell[0])
                    if gyz2 + gx * gx >= r2cell:
                        continue
                    cc = row + xx
                    for s in range(cell_start[cc], cell_start[cc + 1]):
                        # xs is x in cell order: contiguous reads in the inner loop;
                        # e = x_i shifted by the period where the cell wrapped (the
                        # minimum image, since a periodic axis spans >= 3 radii)
                        d0 = e0 - xs[s, 0]
                        d1 = e1 - xs[s, 1]
                        d2 = e2 - xs[s, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < r2max:
                            if m < cap:
                                buf[i, m] = order[s]
                            m += 1
        counts[i] = m


@njit(cache=True, parallel=True)
def _compact(buf, counts, start, index):
    for i in prange(counts.shape[0]):
        s0 = start[i]
        for k in range(counts[i]):
            index[s0 + k] = buf[i, k]


@njit(cache=True)
def _bounds(x):
    """Lower and upper corner of the points and whether all coordinates are finite."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    finite = True
    for i in range(x.shape[0]):
        for k in range(3):
            v = x[i, k]
            if not np.isfinite(v):
                finite = False
            elif v < lo[k]:
                lo[k] = v
            if np.isfinite(v) and v > hi[k]:
                hi[k] = v
    return lo, hi, finite


def grid_layout(
    x: np.ndarray, radius: float, box: np.ndarray, box_origin: np.ndarray, reach: int = REACH
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin, cell edge (``radius / reach``) and cell counts per axis for ``x`` (n, 3) in m."""
    if len(x):
        lo, hi, finite = _bounds(np.ascontiguousarray(x, np.float64))
    else:
        lo, hi, finite = np.zeros(3), np.zeros(3), True
    origin = lo.astype(np.float64).copy()
    edge = float(radius) / reach
    cell = np.full(3, edge)
    ncell = np.maximum(1, np.floor((hi - lo) / edge).astype(np.int64) + 1)
    for k in range(3):
        if box[k] > 0.0:
            n = int(np.floor(box[k] / edge))
            if n < 2 * reach + 1:
                raise NumericalError(
                    f"periodic axis {k} of length {box[k]} m is shorter than "
                    f"{(2 * reach + 1) / reach:g} search radii ({(2 * reach + 1) * edge:g} m); "
                    "enlarge the box or shrink the smoothing radius"
                )
            origin[k] = box_origin[k]
            cell[k] = box[k] / n
            ncell[k] = n
    total = int(np.prod(ncell))
    if total > MAX_CELLS or not finite:
        raise NumericalError(
            f"neighbour grid would need {total} cells for a particle cloud spanning "
            f"{lo} .. {hi} m: particles have escaped the domain (unstable time step?)"
        )
    return origin, cell, ncell


def build_neighbours(
    x: np.ndarray,
    radius: float,
    box: np.ndarray | None = None,
    box_origin: np.ndarray | None = None,
    active: np.ndarray | None = None,
    capacity: int | None = None,
) -> Neighbours:
    """Neighbour lists of every particle within ``radius`` (m), itself included.

    Parameters
    ----------
    x
        (n, 3) positions, m.
    radius
        Search radius, m.
    box
        (3,) periods of periodic axes in m (0 for a non-periodic axis).
    box_origin
        (3,) lower corner of the periodic box, m.
    active
        (n,) bool: only these particles get lists (all particles can be
        neighbours); static walls need none.
    capacity
        Expected maximum neighbour count: one pass into an (n, capacity)
        buffer instead of count + fill passes (falls back when exceeded).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[0.0, 0, 0], [0.5, 0, 0], [2.0, 0, 0]])
    >>> nb = build_neighbours(x, 1.0)
    >>> sorted(nb.index[nb.start[0]:nb.start[1]].tolist())
    [0, 1]
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    box = np.zeros(3) if box is None else np.asarray(box, np.float64)
    box_origin = np.zeros(3) if box_origin is None else np.asarray(box_origin, np.float64)
    origin, cell, ncell = grid_layout(x, radius, box, box_origin, REACH)
    cid = _cell_of(x, origin, cell, ncell, box)
    cell_start, order = _counting_sort(cid, int(np.prod(ncell)))
    n = x.shape[0]
    act = np.ones(n, np.bool_) if active is None else np.ascontiguousarray(active, np.bool_)
    if capacity:
        buf = np.empty((n, int(capacity)), np.int32)
        counts = np.empty(n, np.int64)
        xs = _gather_rows(x, order, origin, box)  # positions in cell order, wrapped
        _scan_capped(
            x,
            xs,
            cid,
            cell_start,
            order,
            origin,
            cell,
            ncell,
            box,
            float(radius),
            int(capacity),
            buf,
            counts,
            act,
            REACH,
        )
        if n == 0 or counts.max() <= capacity:
            start = np.zeros(n + 1, np.int64)
            np.cumsum(counts, out=start[1:])
            index = np.empty(int(start[-1]), np.int32)
            _compact(buf, counts, start, index)
            return Neighbours(start, index, float(radius))
    start = np.zeros(n + 1, np.int64)
    dummy = np.empty(0, np.int32)
    _scan(x, cid, cell_start, order, ncell, box, float(radius), start, dummy, True, act, REACH)
    start = np.cumsum(start)
    index = np.empty(int(start[-1]), np.int32)
    _scan(x, cid, cell_start, order, ncell, box, float(radius), start, index, False, act, REACH)
    return Neighbours(start, index, float(radius))

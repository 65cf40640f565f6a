"""Numba kernels of the exact search: weighted Canberra, weighted squared Euclidean, intersection.

One kernel factory, :func:`_make_kernels`, writes every kernel from one source:

* **dtype-agnostic**: rows are float32, or float16 given as ``uint16`` bits and
  decoded in registers by LLVM's ``fpext half`` (F16C ``vcvtph2ps`` on x86);
  :func:`as_float32` picks the decoding at compile time, so numba compiles one
  specialisation per dtype from the same source.
* **one metric per kernel**: the metric is a closure constant of the factory,
  so its branches fold away (:data:`CELL_SCORES`, :data:`RUN_SCORES`).
* **sparse in the weights**: a cell of weight zero contributes nothing to
  Eq. 1/2, so it is never read. Each query comes with its list of active
  cells (:func:`active_cells`, computed once per query) or of runs of
  consecutive active cells (:func:`active_runs`).
* **two layouts**: the stored ``(images, cells, bins)`` rows as read from the
  store (:data:`RUN_SCORES`, what the streamed search uses), or the cell-major
  blocks of :func:`pack_cells` (:data:`CELL_SCORES`, what
  :class:`retrieval.search.PackedIndex` keeps in memory): ``B`` images per
  block, each bin of a cell ``B`` contiguous values (one per image), so the
  inner loop runs across images in SIMD lanes with no horizontal sums, a
  Canberra query bin of 0 needs no division, and skipping a cell skips
  ``bins * B`` contiguous values: the work and the memory traffic fall with
  the fraction of active cells.

Sums are float32 within a run or a cell of one image and float64 across them
(intersection: float64 throughout).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic, overload

_TINY = np.float32(np.finfo(np.float32).tiny)
_INV_TINY = np.float32(1.0 / np.finfo(np.float32).tiny)  # 2**126, exact
_ONE = np.float32(1.0)

#: Metric codes of :func:`cell_scores`.
CANBERRA, SQEUCLIDEAN, INTERSECTION = 0, 1, 2
METRIC_CODES = {"canberra": CANBERRA, "sqeuclidean": SQEUCLIDEAN, "intersection": INTERSECTION}


@intrinsic
def half_bits_to_float32(typingctx, bits):  # pragma: no cover - compiled
    """float32 value of float16 bits (``uint16``): LLVM ``fpext half``, i.e. F16C vcvtph2ps."""
    if bits != types.uint16:
        return None

    def codegen(context, builder, signature, args):
        return builder.fpext(builder.bitcast(args[0], ir.HalfType()), ir.FloatType())

    return types.float32(types.uint16), codegen


def as_float32(value):  # pragma: no cover - replaced by the overload in compiled code
    """float32 of a stored element: float16 bits (``uint16``) decoded, float32 as is."""
    raise NotImplementedError("as_float32 is only callable from numba-compiled code")


@overload(as_float32, inline="always")
def _as_float32_overload(value):  # pragma: no cover - compiled
    if value == types.uint16:
        return lambda value: half_bits_to_float32(value)
    return lambda value: np.float32(value)


@njit(fastmath=True, inline="always")
def _term(a, v, metric):  # pragma: no cover - compiled
    # one element of a metric; ``metric`` is loop-invariant, LLVM unswitches the branches
    if metric == CANBERRA:
        return abs(a - v) / max(abs(a) + abs(v), _TINY)
    if metric == SQEUCLIDEAN:
        d = a - v
        return d * d
    return min(a, v)


def _make_kernels(metric: int) -> tuple[Any, Any]:
    """The two kernels of one metric, compiled with ``metric`` as a constant.

    The kernel factory of the module: the metric is a closure constant, so
    its branches in :func:`_term` fold away and each metric gets straight-line
    loops, while the dtype (float32 or ``uint16`` float16 bits) is left to
    numba's type dispatch. The returned ``cell_scores(x, q, cells, cell_w,
    n_active, n_images, out)`` and ``run_scores(x, q, wf, starts, stops,
    n_runs, out)`` are described in :data:`CELL_SCORES` and :data:`RUN_SCORES`.
    """
    # float32 sums (LLVM vectorises them), except intersection: SP-SIFT bins take few
    # distinct values, so exact ties are common and must stay ties (broken by image index),
    # not be decided by float32 rounding order
    zero = np.float64(0.0) if metric == INTERSECTION else np.float32(0.0)
    cell_dtype = np.float64 if metric == INTERSECTION else np.float32

    @njit(fastmath=True, cache=True)
    def run(xs, qs, ws):  # pragma: no cover - compiled
        # sum_i ws[i] term(qs[i], xs[i]) over contiguous 1-D views (ws None: unweighted)
        s = zero
        if ws is None:
            for i in range(xs.shape[0]):
                s += _term(qs[i], as_float32(xs[i]), metric)
        else:
            for i in range(xs.shape[0]):
                s += ws[i] * _term(qs[i], as_float32(xs[i]), metric)
        return s

    @njit(nogil=True, fastmath=True, cache=True)
    def cell_scores(x, q, cells, cell_w, n_active, n_images, out, blk0, blk1):  # pragma: no cover
        # serial over blocks [blk0, blk1) and without the GIL: the caller's threads split the blocks
        _, _, n_bins, b_len = x.shape
        nq = q.shape[0]
        for blk in range(blk0, blk1):
            acc = np.empty(b_len)  # float64 across cells
            cell = np.empty(b_len, dtype=cell_dtype)  # one cell's sum per image
            base = blk * b_len
            for j in range(nq):
                acc[:] = 0.0
                for t in range(n_active[j]):
                    c = cells[j, t]
                    cell[:] = 0.0
                    for f in range(n_bins):
                        # one bin of B images: contiguous, vectorised across the images
                        a, xf = q[j, c, f], x[blk, c, f]
                        if metric == CANBERRA and a == 0:
                            # |0 - v| / max(|v|, tiny) is 1, or |v| / tiny below tiny: no division
                            for i in range(b_len):
                                cell[i] += min(abs(as_float32(xf[i])) * _INV_TINY, _ONE)
                        else:
                            for i in range(b_len):
                                cell[i] += _term(a, as_float32(xf[i]), metric)
                    wc = cell_w[j, t]
                    for i in range(b_len):
                        acc[i] += wc * cell[i]
                for i in range(min(b_len, n_images - base)):
                    out[j, base + i] = acc[i]

    @njit(nogil=True, fastmath=True, cache=True)
    def run_scores(x, q, wf, starts, stops, n_runs, out, b0, b1):  # pragma: no cover
        # serial over images [b0, b1) and without the GIL, as cell_scores
        for b in range(b0, b1):
            xb = x[b]
            for j in range(q.shape[0]):
                acc = 0.0
                for t in range(n_runs[j]):
                    s0, s1 = starts[j, t], stops[j, t]
                    acc += run(xb[s0:s1], q[j, s0:s1], wf[j, s0:s1])
                out[j, b] = acc

    return cell_scores, run_scores


_KERNELS = {code: _make_kernels(code) for code in METRIC_CODES.values()}

#: ``CELL_SCORES[metric](x, q, cells, cell_w, n_active, n_images, out, blk0, blk1)``: packed layout.
#:
#: out[j, b] = sum over the active cells c of query j of w[j, c] * term(q[j, c], x[b, c]),
#: with ``x`` (blocks, cells, bins, B) float32 or ``uint16`` (float16 bits) of
#: :func:`pack_cells` (image ``block * B + i`` in ``x[block, :, :, i]``), ``q``
#: (queries, cells, bins) float32, ``cells``/``cell_w`` (queries, m) the active
#: cells of each query and their weights and ``n_active`` (queries,) how many
#: (:func:`active_cells`); the images of blocks ``blk0 <= block < blk1`` among
#: the first ``n_images`` are written to ``out`` (queries, n_images) float64.
#: One call runs on one thread and releases the GIL (``nogil``): callers split
#: the blocks over their own threads (:func:`retrieval.search.PackedIndex.search`).
#: Term: Canberra ``|q-x|/(|q|+|x|)`` (0/0 -> 0), squared difference, or ``min(q, x)``.
CELL_SCORES = {name: _KERNELS[code][0] for name, code in METRIC_CODES.items()}

#: ``RUN_SCORES[metric](x, q, wf, starts, stops, n_runs, out, b0, b1)``: stored layout.
#:
#: out[j, b] = sum over the runs of query j of sum_f wf[j, f] term(q[j, f], x[b, f]),
#: with ``x`` (images, F) float32 or ``uint16`` rows as read from the store,
#: ``q`` and ``wf`` (queries, F) float32 queries and per-feature weights,
#: ``starts``/``stops`` (queries, m) and ``n_runs`` (queries,) the runs of
#: consecutive active cells (:func:`active_runs`): features of weight zero are
#: never read. Images ``b0 <= b < b1`` are scored, on one thread without the GIL.
RUN_SCORES = {name: _KERNELS[code][1] for name, code in METRIC_CODES.items()}


#: Longest run of :func:`run_scores` (features): float32 partial sums stay short.
RUN_FEATURES = 256


def active_runs(
    weights: np.ndarray, n_features: int, max_run: int = RUN_FEATURES
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-feature weights and the runs of consecutive non-zero-weight cells of each query.

    Parameters
    ----------
    weights
        (queries, cells) weights of each query's cells.
    n_features
        Features per cell.
    max_run
        Longest run in features (rounded down to whole cells, at least one cell).

    Returns
    -------
    tuple
        ``wf`` (queries, cells * n_features) float32, ``starts``/``stops``
        (queries, m) int64 feature ranges (left-aligned, zero padded) and
        ``n_runs`` (queries,) int64.

    Examples
    --------
    >>> wf, starts, stops, n_runs = active_runs(np.array([[1.0, 2.0, 0.0, 1.0]]), 3, max_run=6)
    >>> wf.shape, starts.tolist(), stops.tolist(), n_runs.tolist()
    ((1, 12), [[0, 9]], [[6, 12]], [2])
    """
    w = np.asarray(weights)
    nq, nc = w.shape
    wf = np.ascontiguousarray(np.repeat(w.astype(np.float32), n_features, axis=1))
    cap = max(1, max_run // n_features)
    runs = []
    for j in range(nq):
        nz = np.flatnonzero(w[j] != 0)
        # split where cells stop being consecutive, then every ``cap`` cells
        groups = np.split(nz, np.flatnonzero(np.diff(nz) != 1) + 1) if nz.size else []
        runs.append(
            [(g[a], g[min(a + cap, g.size) - 1] + 1) for g in groups for a in range(0, g.size, cap)]
        )
    m = max(1, max(len(r) for r in runs))
    starts = np.zeros((nq, m), dtype=np.int64)
    stops = np.zeros((nq, m), dtype=np.int64)
    for j, r in enumerate(runs):
        for t, (a, b) in enumerate(r):
            starts[j, t], stops[j, t] = a * n_features, b * n_features
    n_runs = np.array([len(r) for r in runs], dtype=np.int64)
    return wf, starts, stops, n_runs


def active_cells(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells of non-zero weight of each query, computed once per query batch.

    Parameters
    ----------
    weights
        (queries, cells) weights of each query's cells.

    Returns
    -------
    tuple
        ``cells`` (queries, m) int64 and ``cell_w`` (queries, m) float32, the
        active cells and their weights (left-aligned, zero padded), and
        ``n_active`` (queries,) int64.

    Examples
    --------
    >>> cells, cell_w, n_active = active_cells(np.array([[0.0, 0.5, 0.0, 1.0], [0, 0, 0, 0]]))
    >>> cells.tolist(), cell_w.tolist(), n_active.tolist()
    ([[1, 3], [0, 0]], [[0.5, 1.0], [0.0, 0.0]], [2, 0])
    """
    w = np.asarray(weights)
    nz = w != 0
    n_active = nz.sum(axis=1).astype(np.int64)
    m = max(1, int(n_active.max(initial=0)))
    cells = np.zeros((w.shape[0], m), dtype=np.int64)
    cell_w = np.zeros((w.shape[0], m), dtype=np.float32)
    for j in range(w.shape[0]):
        idx = np.flatnonzero(nz[j])
        cells[j, : idx.size] = idx
        cell_w[j, : idx.size] = w[j, idx]
    return cells, cell_w, n_active


def pack_cells(x: np.ndarray, block: int, out: np.ndarray | None = None, start: int = 0):
    """Bin-major blocks ``(blocks, cells, bins, block)`` of ``(images, cells, bins)`` rows.

    Within a block, one bin of one cell is ``block`` contiguous values (one per
    image), so the kernels vectorise across images and skipping a cell skips
    ``bins * block`` contiguous values. Images past the end are zero (their
    scores are never written). With ``out`` given, ``x`` is written into it as
    images ``start, start + 1, ...``, so a store can be packed chunk by chunk.

    Examples
    --------
    >>> x = np.arange(2 * 3 * 2, dtype=np.float32).reshape(2, 3, 2)
    >>> p = pack_cells(x, block=4)
    >>> p.shape, p[0, 1, 0].tolist(), p[0, 1, 1].tolist()
    ((1, 3, 2, 4), [2.0, 8.0, 0.0, 0.0], [3.0, 9.0, 0.0, 0.0])
    """
    n, n_cells, n_bins = x.shape
    if out is None:
        out = np.zeros((-(-n // block), n_cells, n_bins, block), dtype=x.dtype)
    off = 0
    while off < n:
        blk, pos = divmod(start + off, block)
        m = min(block - pos, n - off)
        out[blk, :, :, pos : pos + m] = x[off : off + m].transpose(1, 2, 0)
        off += m
    return out


@njit(parallel=True, cache=True)
def half_to_float32(x):  # pragma: no cover - compiled
    """Decode (rows, F) float16 bits (``uint16``) to float32 in parallel (numpy's cast is slow)."""
    out = np.empty(x.shape, dtype=np.float32)
    for b in prange(x.shape[0]):
        xb = x[b]
        ob = out[b]
        for i in range(xb.shape[0]):
            ob[i] = half_bits_to_float32(xb[i])
    return out

"""Exact top-k search over descriptor indexes: in memory, streamed from a store, or sharded on Dask.

Metrics (all per-query weights over cells, see :mod:`retrieval.similarity`):

* ``"canberra"``: weighted Canberra distance ``sum_c w_c sum_i |q-x|/(|q|+|x|)``
  (0/0 -> 0), ascending; ranking by it equals ranking by Eq. 2 descending.
* ``"sqeuclidean"``: weighted squared Euclidean ``sum_c w_c ||q_c - x_c||^2``,
  ascending; equals Eq. 1 descending. Batched queries go through BLAS as one
  inner product over ``[x, |x_c|^2 per cell]`` (``-2 w_c q`` and ``w_c``).
* ``"intersection"``: histogram intersection, *descending* (returned as is;
  internally ranked by its negative).

Cells with zero weight are never read by the numba kernels (VA with a
threshold reads only the salient cells). Ties are broken by the smaller image
index, so results are deterministic and equal to a brute-force ``numpy``
ranking. :func:`search` and :func:`search_store` stream blocks of images
(memory: one block; float16 is decoded in registers); :class:`PackedIndex`
reads a store once into a cell-major in-memory layout where a query's cost
falls with its fraction of non-zero-weight cells (the fast path for many
queries); :func:`search_sharded` splits the images over Dask workers. Within a
process the kernels run on :mod:`retrieval.blockpool`'s threads (numba's thread
count, sleeping when idle), not in numba's OpenMP regions.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from .blockpool import default_threads, run_blocks
from .kernels import (
    CELL_SCORES,
    RUN_SCORES,
    active_cells,
    active_runs,
    half_to_float32,
    pack_cells,
)


@dataclass(frozen=True)
class TopK:
    """Result of a search: ``(queries, k)`` scores and image indices, best first.

    ``scores`` are distances for ``canberra``/``sqeuclidean`` (ascending) and
    intersections for ``intersection`` (descending). Missing entries (fewer
    than k images) have index -1.
    """

    scores: np.ndarray
    indices: np.ndarray
    metric: str


# --------------------------------------------------------------------------- block scoring


def _as3d(a: np.ndarray, n_cells: int | None) -> np.ndarray:
    if a.ndim == 2 and n_cells is not None:
        return a.reshape(a.shape[0], n_cells, -1)
    if a.ndim == 2:
        return a[:, None, :]
    return a.reshape(a.shape[0], a.shape[1], -1)


#: Below this many (query, feature, image) terms a block runs on one thread: starting the
#: parallel region costs more than it saves (and much more on a contended machine).
SERIAL_BELOW = 4_000_000


@contextlib.contextmanager
def _threads_for(work: int) -> Iterator[None]:
    import numba

    if work >= SERIAL_BELOW or numba.get_num_threads() == 1:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def block_scores(
    block: np.ndarray,
    queries: np.ndarray,
    weights: np.ndarray,
    metric: str,
    *,
    method: str = "auto",
) -> np.ndarray:
    """Scores (queries, images) of one block, oriented so that smaller = closer.

    Parameters
    ----------
    block
        (images, cells, features) descriptors (float32 or float16).
    queries
        (queries, cells, features) float32.
    weights
        (queries, cells) float64 per-query cell weights.
    metric
        ``"canberra"``, ``"sqeuclidean"`` or ``"intersection"``.
    method
        ``"numba"``, ``"blas"`` (sqeuclidean only) or ``"auto"`` (BLAS from 4 queries on).
    """
    with _threads_for(int(np.asarray(block).size) * int(queries.shape[0])):
        return _block_scores(block, queries, weights, metric, method)


def _stored(block: np.ndarray) -> np.ndarray:
    """float32 rows, or float16 rows as their ``uint16`` bits (the kernel decodes them)."""
    if np.asarray(block).dtype == np.float16:
        return np.ascontiguousarray(block).view(np.uint16)
    return np.ascontiguousarray(block, dtype=np.float32)


def _kernel_weights(weights: np.ndarray, metric: str) -> np.ndarray:
    # intersection has one "cell" of weight -1: the kernel then returns -sum(min), smaller = closer
    if metric == "intersection":
        return -np.ones((weights.shape[0], 1))
    return weights


def _check_metric(metric: str) -> None:
    if metric not in RUN_SCORES:
        raise ValueError(
            f"unknown metric {metric!r}; expected canberra, sqeuclidean or intersection"
        )


def _block_scores(
    block: np.ndarray, queries: np.ndarray, weights: np.ndarray, metric: str, method: str
) -> np.ndarray:
    _check_metric(metric)
    x = _stored(block)
    nb = x.shape[0]
    out = np.empty((queries.shape[0], nb))
    use_blas = metric == "sqeuclidean" and (
        method == "blas" or (method == "auto" and queries.shape[0] >= 4)
    )
    if not use_blas:
        n_features = x.shape[2] if x.ndim == 3 else x.shape[1]
        runs = active_runs(_kernel_weights(weights, metric), n_features)
        qflat, xflat = queries.reshape(queries.shape[0], -1), x.reshape(nb, -1)
        kernel = RUN_SCORES[metric]
        threads = 1 if x.size * queries.shape[0] < SERIAL_BELOW else default_threads()
        run_blocks(lambda b0, b1: kernel(xflat, qflat, *runs, out, b0, b1), nb, threads)
        return out
    flat = x.reshape(nb, -1)
    half = x.dtype == np.uint16
    x64 = (half_to_float32(flat) if half else flat).astype(np.float64)
    x64 = x64.reshape(x.shape)
    q64 = queries.astype(np.float64)
    cell_norms = np.einsum("bcf,bcf->bc", x64, x64)
    qw = (q64 * weights[:, :, None]).reshape(q64.shape[0], -1)
    const = np.einsum("jcf,jcf,jc->j", q64, q64, weights)
    dist = cell_norms @ weights.T - 2.0 * (x64.reshape(nb, -1) @ qw.T)
    return np.maximum(dist.T + const[:, None], 0.0)


def select_topk(scores: np.ndarray, indices: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest scores of each row (ties: smaller index first), sorted.

    Parameters
    ----------
    scores
        (queries, m) float64, smaller = better; ``inf`` marks excluded entries.
    indices
        (queries, m) or (m,) int64 image indices of the columns.
    """
    q, m = scores.shape
    idx = np.broadcast_to(indices, scores.shape)
    if m > 4 * k:
        kth = np.partition(scores, k - 1, axis=1)[:, k - 1 : k]
        keep = scores <= kth
        out_s = np.full((q, k), np.inf)
        out_i = np.full((q, k), -1, dtype=np.int64)
        for j in range(q):
            s, i = scores[j, keep[j]], idx[j, keep[j]]
            order = np.lexsort((i, s))[:k]
            out_s[j, : order.size], out_i[j, : order.size] = s[order], i[order]
        return out_s, out_i
    order = np.lexsort((idx, scores), axis=1)[:, :k]
    out_s = np.take_along_axis(scores, order, 1)
    out_i = np.take_along_axis(idx, order, 1).astype(np.int64)
    if out_s.shape[1] < k:
        pad = k - out_s.shape[1]
        out_s = np.pad(out_s, ((0, 0), (0, pad)), constant_values=np.inf)
        out_i = np.pad(out_i, ((0, 0), (0, pad)), constant_values=-1)
    return out_s, out_i


def merge_topk(
    parts: Iterable[tuple[np.ndarray, np.ndarray]], k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Merge partial (scores, indices) top-k lists into the global top-k (same tie rule)."""
    parts = list(parts)
    s = np.concatenate([p[0] for p in parts], axis=1)
    i = np.concatenate([p[1] for p in parts], axis=1)
    s = np.where(i < 0, np.inf, s)
    return select_topk(s, i, k)


def _prepare(
    queries: np.ndarray, weights: np.ndarray | None, n_cells: int | None
) -> tuple[np.ndarray, np.ndarray]:
    q = np.asarray(queries, dtype=np.float32)
    if n_cells is not None and q.ndim >= 1 and q.shape[0] == n_cells and q.ndim in (1, 2):
        q = q[None]
    q = np.ascontiguousarray(_as3d(q, n_cells))
    if weights is None:
        w = np.ones(q.shape[:2])
    else:
        w = np.asarray(weights, dtype=np.float64).reshape(q.shape[0], -1)
        if w.shape[1] != q.shape[1]:
            raise ValueError(f"weights: expected {q.shape[1]} cells per query, got {w.shape[1]}")
    return q, np.ascontiguousarray(w)


def _finish(s: np.ndarray, i: np.ndarray, metric: str) -> TopK:
    if metric == "intersection":
        s = -s
    return TopK(s, i, metric)


def _search_blocks(
    blocks: Iterable[tuple[int, np.ndarray]],
    q: np.ndarray,
    w: np.ndarray,
    metric: str,
    k: int,
    exclude: np.ndarray | None,
    method: str,
) -> tuple[np.ndarray, np.ndarray]:
    best_s = np.full((q.shape[0], k), np.inf)
    best_i = np.full((q.shape[0], k), -1, dtype=np.int64)
    for start, data in blocks:
        x = np.asarray(data)  # (images, cells, features) whatever the stored layout
        x = x.reshape(x.shape[0], q.shape[1], -1)
        sc = block_scores(x, q, w, metric, method=method)
        idx = np.arange(start, start + sc.shape[1], dtype=np.int64)
        if exclude is not None:
            sc[np.asarray(exclude)[:, None] == idx[None, :]] = np.inf
        best_s, best_i = merge_topk([(best_s, best_i), select_topk(sc, idx, k)], k)
    return best_s, best_i


def search(
    queries: np.ndarray,
    database: np.ndarray,
    *,
    metric: str,
    k: int = 10,
    weights: np.ndarray | None = None,
    exclude: np.ndarray | None = None,
    block_images: int = 2048,
    method: str = "auto",
) -> TopK:
    """Exact top-k of in-memory descriptors, processed ``block_images`` rows at a time.

    Parameters
    ----------
    queries
        (queries, cells, features) or one (cells, features) query; for
        ``intersection`` (queries, bins).
    database
        (images, cells, features) (or (images, bins)); float32 or float16,
        any array supporting slicing (e.g. an ``h5py`` dataset).
    metric
        ``"canberra"``, ``"sqeuclidean"`` or ``"intersection"``.
    k
        Number of results.
    weights
        (queries, cells) weights of each query (``None``: unweighted).
    exclude
        (queries,) image index to leave out per query (the query itself), or ``None``.
    block_images
        Images per block (bounds memory).
    method
        Kernel choice for ``sqeuclidean`` (see :func:`block_scores`).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> db = rng.random((50, 4, 3), dtype=np.float32)
    >>> search(db[7], db, metric="canberra", k=3).indices[0, 0]
    np.int64(7)
    """
    n = database.shape[0]
    n_cells = None if metric == "intersection" else database.shape[1]
    if metric == "intersection":
        q = np.ascontiguousarray(
            np.asarray(queries, dtype=np.float32).reshape(-1, 1, database.shape[1])
        )
        w = np.ones((q.shape[0], 1))
    else:
        q, w = _prepare(queries, weights, n_cells)
    ex = None if exclude is None else np.asarray(exclude, dtype=np.int64).reshape(-1)
    blocks = ((s, database[s : s + block_images]) for s in range(0, n, block_images))
    s, i = _search_blocks(blocks, q, w, metric, k, ex, method)
    return _finish(s, i, metric)


def search_store(
    path: str | os.PathLike,
    group: str,
    variable: str,
    queries: np.ndarray,
    *,
    metric: str,
    k: int = 10,
    weights: np.ndarray | None = None,
    exclude: np.ndarray | None = None,
    start: int = 0,
    stop: int | None = None,
    max_bytes: int = 64 * 2**20,
    method: str = "auto",
) -> TopK:
    """Exact top-k streamed from ``group/variable`` of a store, one chunk-aligned block at a time.

    Indices are global image indices; ``start``/``stop`` restrict the range
    (what a shard of :func:`search_sharded` does). Memory: one block
    (``max_bytes``) plus the results.
    """
    from cgstore.formats.blocks import iter_blocks, variable_info

    info = variable_info(path, group, variable)
    shape = info["shape"]
    n_cells = None if metric == "intersection" else shape[1]
    if metric == "intersection":
        q = np.ascontiguousarray(np.asarray(queries, dtype=np.float32).reshape(-1, 1, shape[1]))
        w = np.ones((q.shape[0], 1))
    else:
        q, w = _prepare(queries, weights, n_cells)
    ex = None if exclude is None else np.asarray(exclude, dtype=np.int64).reshape(-1)
    blocks = (
        (b.start, b.data)
        for b in iter_blocks(
            path, group, variable, "image", max_bytes=max_bytes, start=start, stop=stop
        )
    )
    s, i = _search_blocks(blocks, q, w, metric, k, ex, method)
    return _finish(s, i, metric)


#: Images per block of :class:`PackedIndex` (one NHOG cell of a block: 31 x 256 float32 = 31 KiB).
PACK_BLOCK = 256


class PackedIndex:
    """Descriptors kept in memory in the cell-major layout, for many fast queries.

    The store (or array) is read once, chunk by chunk, into
    ``(blocks, cells, bins, PACK_BLOCK)`` blocks (:func:`retrieval.kernels.pack_cells`):
    a query then reads only its cells of non-zero weight, each bin a contiguous
    run of ``PACK_BLOCK`` images, so a VA query with threshold T costs the
    salient fraction of an unweighted one. Results equal :func:`search` on the
    same data (scores to float32 rounding, ties by image index).

    Parameters
    ----------
    packed
        The packed blocks (float32, or float16 as stored).
    n_images, n_bins
        Number of images and of bins per cell.
    flat
        Whether the descriptor is one vector per image (SP-SIFT: one "cell").

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> db = rng.random((600, 4, 3), dtype=np.float32)
    >>> index = PackedIndex.from_array(db)
    >>> index.search(db[7], metric="canberra", k=3).indices[0, 0]
    np.int64(7)
    >>> w = np.array([[0.0, 1.0, 0.0, 0.0]])  # only cell 1 counts
    >>> bool((index.search(db[7], metric="canberra", weights=w).indices
    ...       == search(db[7], db, metric="canberra", weights=w).indices).all())
    True
    """

    def __init__(self, packed: np.ndarray, n_images: int, n_bins: int, *, flat: bool = False):
        self.packed = packed
        self.n_images = int(n_images)
        self.n_bins = int(n_bins)
        self.flat = flat

    @property
    def n_cells(self) -> int:
        return self.packed.shape[1]

    @property
    def nbytes(self) -> int:
        return int(self.packed.nbytes)

    @staticmethod
    def packed_nbytes(shape: tuple[int, ...], dtype: np.dtype | str) -> int:
        """Bytes a :class:`PackedIndex` of stored ``shape`` (images, cells[, bins]) takes."""
        n, cells, bins = (shape[0], 1, shape[1]) if len(shape) == 2 else shape[:3]
        blocks = -(-n // PACK_BLOCK)
        return blocks * cells * bins * PACK_BLOCK * np.dtype(dtype).itemsize

    @classmethod
    def from_array(cls, database: np.ndarray, *, dtype: str | None = None) -> PackedIndex:
        """Pack (images, cells, bins) or (images, bins) descriptors (``dtype``: keep or cast)."""
        x = np.asarray(database)
        flat = x.ndim == 2
        x = x.reshape(x.shape[0], 1, -1) if flat else x.reshape(x.shape[0], x.shape[1], -1)
        dt = np.dtype(dtype) if dtype is not None else _storage_dtype(x.dtype)
        packed = pack_cells(x.astype(dt, copy=False), PACK_BLOCK)
        return cls(packed, x.shape[0], x.shape[2], flat=flat)

    @classmethod
    def from_store(
        cls,
        path: str | os.PathLike,
        group: str,
        variable: str,
        *,
        dtype: str | None = None,
        max_bytes: int = 64 * 2**20,
        memory_budget: int = 8 * 2**30,
    ) -> PackedIndex:
        """Read ``group/variable`` of a store once, chunk by chunk, into a packed index.

        Raises :class:`formats.errors.StoreError` when the packed index would
        exceed ``memory_budget`` bytes (then search the store with
        :func:`search_store`, which streams it, or pack it as float16).
        """
        from cgstore.formats.blocks import iter_blocks, variable_info
        from cgstore.formats.errors import StoreError

        info = variable_info(path, group, variable)
        shape = tuple(info["shape"])
        dt = np.dtype(dtype) if dtype is not None else _storage_dtype(np.dtype(info["dtype"]))
        need = cls.packed_nbytes(shape, dt)
        if need > memory_budget:
            raise StoreError(
                f"{path}: {group}/{variable} {shape} packed as {dt} needs {need / 2**30:.2f} GiB, "
                f"more than the memory budget of {memory_budget / 2**30:.2f} GiB; raise "
                "memory_budget, pack it as float16, or use search_store (streams it)"
            )
        flat = len(shape) == 2
        cells, bins = (1, shape[1]) if flat else (shape[1], int(np.prod(shape[2:])))
        blocks = -(-shape[0] // PACK_BLOCK)
        packed = np.zeros((blocks, cells, bins, PACK_BLOCK), dtype=dt)
        for b in iter_blocks(path, group, variable, "image", max_bytes=max_bytes):
            x = np.asarray(b.data).reshape(-1, cells, bins).astype(dt, copy=False)
            pack_cells(x, PACK_BLOCK, out=packed, start=b.start)
        return cls(packed, shape[0], bins, flat=flat)

    def search(
        self,
        queries: np.ndarray,
        *,
        metric: str,
        k: int = 10,
        weights: np.ndarray | None = None,
        exclude: np.ndarray | None = None,
        threads: int | None = None,
    ) -> TopK:
        """Exact top-k, as :func:`search` (same arguments, same results).

        The blocks are split over ``threads`` threads (default: numba's
        thread count, at most the CPUs; one below :data:`SERIAL_BELOW`
        terms) that take chunks of blocks as they go and sleep when idle
        (:func:`retrieval.blockpool.run_blocks`).
        """
        _check_metric(metric)
        if self.flat:
            q3 = np.asarray(queries, dtype=np.float32).reshape(-1, 1, self.n_bins)
            w = np.ones((q3.shape[0], 1))
        else:
            q3, w = _prepare(queries, weights, self.n_cells)
        qp = np.ascontiguousarray(q3.reshape(q3.shape[0], q3.shape[1], -1))
        x = self.packed.view(np.uint16) if self.packed.dtype == np.float16 else self.packed
        cells, cell_w, n_active = active_cells(_kernel_weights(w, metric))
        out = np.empty((qp.shape[0], self.n_images))
        work = int(n_active.sum()) * self.n_images * qp.shape[2]
        if threads is None:
            threads = 1 if work < SERIAL_BELOW else default_threads()
        kernel = CELL_SCORES[metric]
        run_blocks(
            lambda b0, b1: kernel(x, qp, cells, cell_w, n_active, self.n_images, out, b0, b1),
            x.shape[0],
            threads,
        )
        if exclude is not None:
            ex = np.asarray(exclude, dtype=np.int64).reshape(-1)
            rows = np.flatnonzero((ex >= 0) & (ex < self.n_images))
            out[rows, ex[rows]] = np.inf
        s, i = select_topk(out, np.arange(self.n_images, dtype=np.int64), k)
        if exclude is not None:  # an excluded image is a missing entry, not a result
            i[np.isinf(s)] = -1
        return _finish(s, i, metric)


def _storage_dtype(dtype: np.dtype) -> np.dtype:
    return np.dtype(np.float16) if dtype == np.float16 else np.dtype(np.float32)


def _shard_job(args: tuple) -> tuple[np.ndarray, np.ndarray]:
    path, group, variable, queries, metric, k, weights, exclude, start, stop, max_bytes = args
    r = search_store(
        path,
        group,
        variable,
        queries,
        metric=metric,
        k=k,
        weights=weights,
        exclude=exclude,
        start=start,
        stop=stop,
        max_bytes=max_bytes,
    )
    s = -r.scores if metric == "intersection" else r.scores
    return s, r.indices


def search_sharded(
    path: str | os.PathLike,
    group: str,
    variable: str,
    queries: np.ndarray,
    *,
    metric: str,
    k: int = 10,
    weights: np.ndarray | None = None,
    exclude: np.ndarray | None = None,
    n_shards: int = 4,
    client: object | None = None,
    max_bytes: int = 64 * 2**20,
) -> TopK:
    """Exact top-k with the image range split in ``n_shards`` shards run on Dask.

    Each shard task reopens the store by path (nothing but the queries and
    the small top-k lists travel); partial lists are merged with the same
    tie rule, so the result equals :func:`search_store`. With a
    ``distributed.Client`` the shards run on its workers, otherwise on the
    local Dask scheduler.
    """
    from cgstore.formats.blocks import variable_info

    n = variable_info(path, group, variable)["shape"][0]
    edges = np.linspace(0, n, max(1, min(n_shards, n)) + 1).round().astype(int)
    jobs = [
        (
            str(path),
            group,
            variable,
            np.asarray(queries),
            metric,
            k,
            weights,
            exclude,
            int(a),
            int(b),
            max_bytes,
        )
        for a, b in zip(edges[:-1], edges[1:], strict=True)
        if b > a
    ]
    if client is not None:
        futures = client.map(_shard_job, jobs, pure=False)
        parts = client.gather(futures)
    else:
        import dask

        parts = dask.compute(*[dask.delayed(_shard_job)(j) for j in jobs])
    s, i = merge_topk(parts, k)
    return _finish(s, i, metric)

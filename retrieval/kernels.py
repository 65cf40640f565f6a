"""Numba kernels of the exact search: weighted Canberra, weighted squared Euclidean, intersection.

Rows are flattened (images, F) float32, or float16 given as ``uint16`` bits and
decoded in registers by LLVM's ``fpext half`` (F16C ``vcvtph2ps`` on x86).
Weights are per feature (the per-cell weights repeated), and chunks of
``CHUNK_FEATURES`` features whose weights are all zero are skipped. Partial
sums are float32 within a chunk, float64 across chunks.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

_TINY = np.float32(np.finfo(np.float32).tiny)


@intrinsic
def half_bits_to_float32(typingctx, bits):  # pragma: no cover - compiled
    """float32 value of float16 bits (``uint16``): LLVM ``fpext half``, i.e. F16C vcvtph2ps."""
    if bits != types.uint16:
        return None

    def codegen(context, builder, signature, args):
        return builder.fpext(builder.bitcast(args[0], ir.HalfType()), ir.FloatType())

    return types.float32(types.uint16), codegen


#: Features per accumulation chunk of the kernels (float32 partial sums, float64 total).
CHUNK_FEATURES = 256


@njit(fastmath=True, cache=True)
def _canberra_run(xs, qs, ws):  # pragma: no cover - compiled
    # a contiguous run as 1-D views: LLVM vectorises this loop, not an offset range(s0, s1)
    s = np.float32(0.0)
    for i in range(xs.shape[0]):
        a = qs[i]
        v = xs[i]
        s += ws[i] * (abs(a - v) / max(abs(a) + abs(v), _TINY))
    return s


@njit(fastmath=True, cache=True)
def _canberra_run_f16(xs, qs, ws):  # pragma: no cover - compiled
    s = np.float32(0.0)
    for i in range(xs.shape[0]):
        a = qs[i]
        v = half_bits_to_float32(xs[i])
        s += ws[i] * (abs(a - v) / max(abs(a) + abs(v), _TINY))
    return s


@njit(fastmath=True, cache=True)
def _sq_run(xs, qs, ws):  # pragma: no cover - compiled
    s = np.float32(0.0)
    for i in range(xs.shape[0]):
        d = qs[i] - xs[i]
        s += ws[i] * (d * d)
    return s


@njit(fastmath=True, cache=True)
def _sq_run_f16(xs, qs, ws):  # pragma: no cover - compiled
    s = np.float32(0.0)
    for i in range(xs.shape[0]):
        d = qs[i] - half_bits_to_float32(xs[i])
        s += ws[i] * (d * d)
    return s


@njit(parallel=True, fastmath=True, cache=True)
def canberra_kernel(x, q, wf, active, chunk, out):  # pragma: no cover - compiled
    """out[j, b] = sum_f wf[j, f] |q[j, f] - x[b, f]| / (|q| + |x|), 0/0 -> 0.

    ``x`` (images, F) and ``q`` (queries, F) float32 rows, ``wf`` (queries, F)
    float32 per-feature weights, ``active`` (queries, chunks) whether a chunk of
    ``chunk`` features has any non-zero weight (chunks without are skipped).
    """
    n = x.shape[1]
    for b in prange(x.shape[0]):
        xb = x[b]
        for j in range(q.shape[0]):
            qj = q[j]
            wj = wf[j]
            acc = 0.0
            for ci in range(active.shape[1]):
                if not active[j, ci]:
                    continue
                s0 = ci * chunk
                s1 = min(s0 + chunk, n)
                acc += _canberra_run(xb[s0:s1], qj[s0:s1], wj[s0:s1])
            out[j, b] = acc


@njit(parallel=True, fastmath=True, cache=True)
def sqeuclidean_kernel(x, q, wf, active, chunk, out):  # pragma: no cover - compiled
    """out[j, b] = sum_f wf[j, f] (q[j, f] - x[b, f])^2 (same layout as :func:`canberra_kernel`)."""
    n = x.shape[1]
    for b in prange(x.shape[0]):
        xb = x[b]
        for j in range(q.shape[0]):
            qj = q[j]
            wj = wf[j]
            acc = 0.0
            for ci in range(active.shape[1]):
                if not active[j, ci]:
                    continue
                s0 = ci * chunk
                s1 = min(s0 + chunk, n)
                acc += _sq_run(xb[s0:s1], qj[s0:s1], wj[s0:s1])
            out[j, b] = acc


@njit(parallel=True, fastmath=True, cache=True)
def canberra_kernel_f16(x, q, wf, active, chunk, out):  # pragma: no cover - compiled
    """:func:`canberra_kernel` on float16 rows given as ``uint16`` bits (decoded in registers)."""
    n = x.shape[1]
    for b in prange(x.shape[0]):
        xb = x[b]
        for j in range(q.shape[0]):
            qj = q[j]
            wj = wf[j]
            acc = 0.0
            for ci in range(active.shape[1]):
                if not active[j, ci]:
                    continue
                s0 = ci * chunk
                s1 = min(s0 + chunk, n)
                acc += _canberra_run_f16(xb[s0:s1], qj[s0:s1], wj[s0:s1])
            out[j, b] = acc


@njit(parallel=True, fastmath=True, cache=True)
def sqeuclidean_kernel_f16(x, q, wf, active, chunk, out):  # pragma: no cover - compiled
    """:func:`sqeuclidean_kernel` on float16 rows given as ``uint16`` bits."""
    n = x.shape[1]
    for b in prange(x.shape[0]):
        xb = x[b]
        for j in range(q.shape[0]):
            qj = q[j]
            wj = wf[j]
            acc = 0.0
            for ci in range(active.shape[1]):
                if not active[j, ci]:
                    continue
                s0 = ci * chunk
                s1 = min(s0 + chunk, n)
                acc += _sq_run_f16(xb[s0:s1], qj[s0:s1], wj[s0:s1])
            out[j, b] = acc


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


def feature_weights(weights: np.ndarray, n_features: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-feature float32 weights and the per-chunk activity mask of the kernels.

    Parameters
    ----------
    weights
        (queries, cells) weights of each query's cells.
    n_features
        Features per cell.

    Returns
    -------
    tuple
        ``wf`` (queries, cells * n_features) float32, ``active`` (queries, chunks)
        bool, and the chunk length (a whole number of cells).

    Examples
    --------
    >>> wf, active, chunk = feature_weights(np.array([[1.0] + [0.0] * 15]), 31)
    >>> wf.shape, chunk, active.tolist()
    ((1, 496), 248, [[True, False]])
    """
    nq, nc = weights.shape
    wf = np.ascontiguousarray(np.repeat(weights.astype(np.float32), n_features, axis=1))
    total = nc * n_features
    chunk = max(n_features, (CHUNK_FEATURES // n_features) * n_features)
    n_chunks = -(-total // chunk)
    padded = np.zeros((nq, n_chunks * chunk), dtype=bool)
    padded[:, :total] = wf != 0
    return wf, np.ascontiguousarray(padded.reshape(nq, n_chunks, chunk).any(axis=2)), chunk


@njit(fastmath=True, cache=True)
def _min_run(xs, qs):  # pragma: no cover - compiled
    # float64 sum: SP-SIFT bins take few distinct values, so exact ties are common and
    # must stay ties (broken by image index), not be decided by float32 rounding order
    s = 0.0
    for i in range(xs.shape[0]):
        s += np.float64(min(qs[i], xs[i]))
    return s


@njit(parallel=True, fastmath=True, cache=True)
def intersection_kernel(x, q, out):  # pragma: no cover - compiled
    """out[j, b] = -sum_i min(q[j, i], x[b, i]) (negated: smaller = closer)."""
    nb, nd = x.shape
    for b in prange(nb):
        xb = x[b]
        for j in range(q.shape[0]):
            qj = q[j]
            acc = 0.0
            for s0 in range(0, nd, 1024):
                s1 = min(s0 + 1024, nd)
                acc += _min_run(xb[s0:s1], qj[s0:s1])
            out[j, b] = -acc

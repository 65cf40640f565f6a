"""numba kernels for the paper's range reduction (``yuv_log``), used by :mod:`formats.color_models`.

The numpy reference implementations in :mod:`formats.color_models` build
several float64 temporaries per call (a channel-last copy, the YUV product,
the log, the quotient, the cast back), about 70 ns a value on this project's
2-core machine. These kernels read the array in its own layout, viewed as
``(outer, channel, inner)``, compute in float64 and write the result's dtype
directly: one pass over memory. Results equal the numpy path to rounding
(tested in ``tests/formats/btf/test_color_kernels.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, parallel=True)
def yuv_log_encode(x: np.ndarray, m: np.ndarray, eps: float, out: np.ndarray) -> None:
    """``out = (log(max(Y, 0) + eps), U / s, V / s)`` with ``s = max(Y, 0) + eps``.

    ``x`` and ``out`` are (outer, 3, inner); ``m`` is RGB -> YUV (3, 3).
    """
    n_outer, _, n_inner = x.shape
    for o in numba.prange(n_outer):
        for i in range(n_inner):
            r = np.float64(x[o, 0, i])
            g = np.float64(x[o, 1, i])
            b = np.float64(x[o, 2, i])
            y = m[0, 0] * r + m[0, 1] * g + m[0, 2] * b
            u = m[1, 0] * r + m[1, 1] * g + m[1, 2] * b
            v = m[2, 0] * r + m[2, 1] * g + m[2, 2] * b
            s = max(y, 0.0) + eps
            out[o, 0, i] = math.log(s)
            out[o, 1, i] = u / s
            out[o, 2, i] = v / s


@numba.njit(cache=True, parallel=True)
def yuv_log_decode(x: np.ndarray, m: np.ndarray, eps: float, out: np.ndarray) -> None:
    """Inverse of :func:`yuv_log_encode`; ``m`` is YUV -> RGB (3, 3)."""
    n_outer, _, n_inner = x.shape
    for o in numba.prange(n_outer):
        for i in range(n_inner):
            s = math.exp(np.float64(x[o, 0, i]))
            y = s - eps
            u = np.float64(x[o, 1, i]) * s
            v = np.float64(x[o, 2, i]) * s
            out[o, 0, i] = m[0, 0] * y + m[0, 1] * u + m[0, 2] * v
            out[o, 1, i] = m[1, 0] * y + m[1, 1] * u + m[1, 2] * v
            out[o, 2, i] = m[2, 0] * y + m[2, 1] * u + m[2, 2] * v


def as_outer_channel_inner(x: np.ndarray, axis: int) -> np.ndarray:
    """A (outer, channel, inner) view of ``x`` around ``axis`` (a copy only if ``x`` is strided)."""
    x = np.ascontiguousarray(x)
    outer = int(np.prod(x.shape[:axis], dtype=np.int64))
    inner = int(np.prod(x.shape[axis + 1 :], dtype=np.int64))
    return x.reshape(outer, x.shape[axis], inner)

"""The per-process cache of decoded column blocks (matrices read with ``cache=True``).

Its own module so that the runners (:mod:`.distributed`), which clear it on every
worker, need not import the matrix view that fills it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Decoded blocks of matrices read with ``cache=True``, per process (see :func:`clear_block_cache`).
_BLOCK_CACHE: dict[tuple, np.ndarray] = {}


#: The last chunk-aligned band of stored values read by a matrix view, per process (one entry).
_BAND_CACHE: dict[tuple, np.ndarray] = {}


def clear_block_cache() -> None:
    """Drop every cached block (and the kept band) of this process."""
    _BLOCK_CACHE.clear()
    _BAND_CACHE.clear()


def cache_fits(matrix: Any, budget_bytes: int, dtype: Any = np.float64) -> bool:
    """Whether the whole matrix (a :class:`~.matrix.BTFMatrix`), decoded, fits the budget.

    ``budget_bytes`` is compared with the matrix's size in ``dtype``.

    Caching is all or nothing: a cyclic pass over more blocks than fit would
    evict every block before it is read again.
    """
    n, m = matrix.shape
    return n * m * np.dtype(dtype).itemsize <= budget_bytes

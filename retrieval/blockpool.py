"""Split a ``nogil`` kernel's blocks over a few threads that sleep when idle.

numba's ``parallel=True`` regions run on OpenMP (or TBB) worker threads that
split the loop statically and busy-wait after each region: on a loaded
machine one descheduled worker holds up the whole region, and the spinning
workers take CPU time from the rest of the query (and from other processes).
:func:`run_blocks` instead hands chunks of blocks to a small pool of Python
threads, each running a serial ``nogil`` numba kernel: the chunks are taken
dynamically (a thread that runs gets more of them), and idle threads block
on a queue, costing no CPU. Dispatch costs tens of microseconds per call.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_size = 0

#: Chunks per thread: a thread descheduled for one chunk delays the call by 1/CHUNKS_PER_THREAD
#: of its share at most, while each chunk stays long enough to amortise its dispatch.
CHUNKS_PER_THREAD = 4


def default_threads() -> int:
    """numba's thread count (``NUMBA_NUM_THREADS``, ``numba.set_num_threads``), at most the CPUs.

    Examples
    --------
    >>> 1 <= default_threads() <= (os.cpu_count() or 1)
    True
    """
    import numba

    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(numba.get_num_threads(), cpus))


def _executor(threads: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size < threads:
            # a smaller pool is dropped, not shut down: a concurrent caller may still submit
            # to it; its threads end once it is garbage-collected
            size = max(threads, (os.cpu_count() or 1) - 1)
            _pool = ThreadPoolExecutor(max_workers=size, thread_name_prefix="cgstore-search")
            _pool_size = size
        return _pool


def _forget_pool() -> None:  # a forked child has the pool object but none of its threads
    global _lock, _pool, _pool_size
    _lock, _pool, _pool_size = threading.Lock(), None, 0  # the lock may have been held at fork


if hasattr(os, "register_at_fork"):  # POSIX; Windows has no fork
    os.register_at_fork(after_in_child=_forget_pool)


def run_blocks(kernel: Callable[[int, int], object], n_blocks: int, threads: int) -> None:
    """Call ``kernel(start, stop)`` on ranges covering ``range(n_blocks)``, on ``threads`` threads.

    The ranges are disjoint, so a kernel writing its own blocks' results
    needs no locking. ``threads <= 1`` (or one block) runs in the calling
    thread. The calling thread runs chunks too, so ``threads`` is the
    number of threads working.

    Examples
    --------
    >>> import numpy as np
    >>> out = np.zeros(10)
    >>> def fill(a, b):
    ...     out[a:b] = np.arange(a, b)
    >>> run_blocks(fill, 10, threads=2)
    >>> out.tolist() == list(range(10))
    True
    """
    if threads <= 1 or n_blocks <= 1:
        kernel(0, n_blocks)
        return
    n_chunks = min(n_blocks, CHUNKS_PER_THREAD * threads)
    edges = [n_blocks * i // n_chunks for i in range(n_chunks + 1)]
    chunks = list(zip(edges[:-1], edges[1:], strict=True))
    todo = iter(chunks)
    lock = threading.Lock()

    def worker() -> None:
        while True:
            with lock:
                chunk = next(todo, None)
            if chunk is None:
                return
            kernel(*chunk)

    futures = [_executor(threads - 1).submit(worker) for _ in range(threads - 1)]
    worker()
    for f in futures:
        f.result()

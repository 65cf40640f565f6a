"""Run block functions in-process or on a Dask cluster, with the same code and the same results.

A *block function* takes ``(matrix, y0, y1, *args)`` — a picklable
:class:`~btfstore.factorize.matrix.BTFMatrix` and a texel-row range — opens the file by
path, and returns something small (arrays of the size of the model, not of
the data). A runner maps it over the blocks of a pass and combines the
results:

- :class:`InProcessRunner` (the default): a plain loop, no services needed;
- :class:`DaskRunner`: one task per block on a ``dask.distributed`` cluster;
  large shared arguments (the current basis) are scattered once per pass,
  results are summed or merged pairwise on the workers and only the final
  one travels back. Writing stays on the calling process.

Start a cluster by hand with ``dask scheduler`` (prints ``tcp://HOST:8786``)
and ``dask worker tcp://HOST:8786`` on each machine (the store file must be
readable at the same path there), then pass ``scheduler="tcp://HOST:8786"``
(``--scheduler`` on the CLI).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import numpy as np

#: Pass arguments (e.g. the current bases) larger than this are scattered to the workers once.
SCATTER_BYTES = 2**16


def add_results(a: Any, b: Any) -> Any:
    """Elementwise sum of two block results (arrays, numbers, ``None`` or tuples of them)."""
    if a is None or b is None:
        return None
    if isinstance(a, tuple):
        return tuple(add_results(x, y) for x, y in zip(a, b, strict=True))
    return a + b


def _tree(items: Iterable[Any], combine: Callable[[Any, Any], Any]) -> Any:
    """Combine items pairwise like a binary counter: O(log n) partial results alive at once.

    The tree's shape depends only on the number of items, so every runner
    combines in the same order and gets the same floating-point result.
    """
    stack: list[tuple[int, Any]] = []
    for item in items:
        stack.append((0, item))
        while len(stack) > 1 and stack[-1][0] == stack[-2][0]:
            (level, b), (_, a) = stack.pop(), stack.pop()
            stack.append((level + 1, combine(a, b)))
    if not stack:
        raise ValueError("nothing to combine: no blocks")
    while len(stack) > 1:
        (_, b), (level, a) = stack.pop(), stack.pop()
        stack.append((level, combine(a, b)))
    return stack[0][1]


class InProcessRunner:
    """Runs block functions one after another in this process."""

    name = "in-process"

    def map(self, fn: Callable, matrix: Any, ranges: Sequence[tuple[int, int]], *args: Any):
        """``[fn(matrix, y0, y1, *args) for (y0, y1) in ranges]``."""
        return list(self._iter(fn, matrix, ranges, args))

    def _iter(self, fn: Callable, matrix: Any, ranges: Sequence[tuple[int, int]], args: tuple):
        from .block_cache import _BAND_CACHE

        try:
            for y0, y1 in ranges:
                yield fn(matrix, y0, y1, *args)
        finally:
            _BAND_CACHE.clear()  # the pass is over: its last band is not needed again

    def map_reduce(
        self, fn: Callable, matrix: Any, ranges: Sequence[tuple[int, int]], *args: Any
    ) -> Any:
        """Sum of ``fn`` over the blocks, pairwise in a tree (same order as :class:`DaskRunner`)."""
        return _tree(self._iter(fn, matrix, ranges, args), add_results)

    def map_tree(
        self,
        leaf: Callable,
        combine: Callable[[Any, Any], Any],
        matrix: Any,
        ranges: Sequence[tuple[int, int]],
        *args: Any,
    ) -> Any:
        """Apply ``leaf`` per block, then ``combine`` results pairwise in a tree."""
        return _tree(self._iter(leaf, matrix, ranges, args), combine)

    def clear_cache(self) -> None:
        """Drop the blocks cached by matrices read with ``cache=True``."""
        from .block_cache import clear_block_cache

        clear_block_cache()


class DaskRunner:
    """Runs block functions as tasks on a ``dask.distributed`` client.

    Parameters
    ----------
    client
        A connected :class:`distributed.Client`.
    """

    name = "dask"

    def __init__(self, client: Any) -> None:
        self.client = client

    def _share(self, args: tuple[Any, ...]) -> list[Any]:
        shared = []
        for a in args:
            arrays = a if isinstance(a, tuple | list) else (a,)
            size = sum(x.nbytes for x in arrays if isinstance(x, np.ndarray))
            if size > SCATTER_BYTES:
                # scatter a tuple of arrays as one object: one future per pass argument
                shared.append(self.client.scatter([a], broadcast=True)[0])
            else:
                shared.append(a)
        return shared

    def _submit(self, fn: Callable, matrix: Any, ranges: Sequence[tuple[int, int]], args: tuple):
        shared = self._share(args)
        matrix = _absolute(matrix)
        return [self.client.submit(fn, matrix, y0, y1, *shared, pure=False) for y0, y1 in ranges]

    def map(self, fn: Callable, matrix: Any, ranges: Sequence[tuple[int, int]], *args: Any):
        """Results of ``fn`` per block, gathered in block order."""
        return self.client.gather(self._submit(fn, matrix, ranges, args))

    def map_reduce(
        self, fn: Callable, matrix: Any, ranges: Sequence[tuple[int, int]], *args: Any
    ) -> Any:
        """Sum of ``fn`` over the blocks, added pairwise on the workers."""
        futures = self._submit(fn, matrix, ranges, args)
        combine = lambda a, b: self.client.submit(add_results, a, b, pure=False)  # noqa: E731
        return _tree(futures, combine).result()

    def map_tree(
        self,
        leaf: Callable,
        combine: Callable[[Any, Any], Any],
        matrix: Any,
        ranges: Sequence[tuple[int, int]],
        *args: Any,
    ) -> Any:
        """``leaf`` per block, ``combine`` pairwise, all on the workers."""
        futures = self._submit(leaf, matrix, ranges, args)
        submit = lambda a, b: self.client.submit(combine, a, b, pure=False)  # noqa: E731
        return _tree(futures, submit).result()

    def clear_cache(self) -> None:
        """Drop the cached blocks on every worker."""
        from .block_cache import clear_block_cache

        self.client.run(clear_block_cache)


Runner = InProcessRunner | DaskRunner


def _is_url(path: Any) -> bool:
    """A store URL (``s3://...``) travels as it is: workers open it themselves."""
    return isinstance(path, str) and "://" in path


def _absolute(matrix: Any) -> Any:
    """``matrix`` with an absolute ``path``: workers run in their own working directory."""
    import dataclasses

    path = getattr(matrix, "path", None)
    if path is None or not dataclasses.is_dataclass(matrix) or os.path.isabs(path) or _is_url(path):
        return matrix
    return dataclasses.replace(matrix, path=type(path)(os.path.abspath(path)))


def get_runner(scheduler: Any = None) -> Runner:
    """A runner for ``scheduler``: ``None`` in-process, a ``Client``, or a runner (as is).

    Use :func:`connect` for an address string (it closes the client afterwards).
    """
    if scheduler is None:
        return InProcessRunner()
    if isinstance(scheduler, InProcessRunner | DaskRunner):
        return scheduler
    if isinstance(scheduler, str):
        raise TypeError(
            "use btfstore.factorize.distributed.connect(address) for a scheduler address"
        )
    return DaskRunner(scheduler)


@contextlib.contextmanager
def connect(scheduler: Any = None, *, timeout_s: float = 10.0) -> Iterator[Runner]:
    """Context manager yielding a runner; an address string connects a ``Client`` for its span.

    Parameters
    ----------
    scheduler
        ``None`` (in-process), ``"tcp://HOST:PORT"`` of a running ``dask
        scheduler``, a :class:`distributed.Client`, or a runner.
    timeout_s
        Connection timeout [s].

    Raises
    ------
    formats.errors.StoreError
        No scheduler answers at the address.
    """
    if not isinstance(scheduler, str):
        yield get_runner(scheduler)
        return
    from cgstore.formats.errors import StoreError
    from distributed import Client

    try:
        client = Client(scheduler, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise StoreError(
            f"no Dask scheduler answers at {scheduler!r} ({exc}); start one with "
            "`dask scheduler` and workers with `dask worker ADDRESS`"
        ) from None
    try:
        yield DaskRunner(client)
    finally:
        client.close()

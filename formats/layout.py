"""How to read a stored variable in slabs along one dimension: a cost model of the storage layout.

Out-of-core algorithms read a variable in *blocks*, slabs along one dimension
(e.g. all directions x a few texel rows of a BTF). When the blocks cut across
the storage chunks (a BTF stored one chunk per image, read in texel rows),
every block decompresses every chunk it touches again: a pass over the data
decompresses the data many times. Three ways to read:

- ``"aligned"``: the blocks start and stop on chunk boundaries (or the variable
  is contiguous): each chunk is decompressed once per pass; nothing to do;
- ``"bands"``: read *bands*, chunk-aligned slabs covering the blocks, and cut
  the blocks out of the band in memory (the last band is kept, so consecutive
  blocks of a band read it once): each chunk decompressed once per pass, at the
  memory cost of one band;
- ``"scratch"``: rechunk once into a raw scratch copy in which every block is
  one contiguous read, then read every pass from there;
- ``"direct"``: read the blocks as they are (the cost the others avoid; chosen
  only when nothing else fits memory and disk).

:func:`plan_reads` compares their costs in *decompressed-byte equivalents*:
``passes x`` the bytes each pass decompresses (weighted by
:data:`READ_WEIGHT` for the source's filters) against one rechunk (a source
read plus a raw write) and ``passes`` raw reads of the scratch copy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

#: Cost of reading one stored byte, relative to decompressing one byte of a deflate-filtered chunk.
READ_WEIGHT = {"compressed": 1.0, "uncompressed": 0.25, "scratch": 0.1}
#: Cost of writing one byte of the raw scratch copy (page cache, then disk).
SCRATCH_WRITE_WEIGHT = 0.3
#: Fixed cost of reading one chunk (index lookup, filter pipeline), in byte equivalents:
#: HDF5 spends ~5 us a chunk, as long as ~1.5 kB of inflate (65536 chunks of 2 kB: 0.42 s
#: a read where 169 chunks of 192 kB take 0.11 s, measured).
CHUNK_OVERHEAD_BYTES = 1536
#: A scratch copy is chosen only when it costs less than this fraction of the best other way
#: (it takes disk space and delays the first pass).
SCRATCH_MARGIN = 0.67
#: Default bound of one band held in memory [bytes].
DEFAULT_BAND_BYTES = 512 * 2**20


@dataclass(frozen=True)
class ReadPlan:
    """The chosen way to read (see the module docstring) and the costs it was chosen from.

    Attributes
    ----------
    mode
        ``"aligned"``, ``"bands"``, ``"scratch"`` or ``"direct"``.
    band
        Length of a band along the iterated dimension (a multiple of the chunk).
    band_bytes
        Bytes of one band (stored dtype).
    costs
        Estimated cost of each feasible mode, decompressed-byte equivalents.
    reason
        One line saying why.
    """

    mode: str
    band: int = 0
    band_bytes: int = 0
    costs: dict[str, float] = field(default_factory=dict)
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def chunk_span(start: int, stop: int, chunk: int, n: int) -> tuple[int, int]:
    """The chunk-aligned range ``[a, b)`` covering ``[start, stop)`` along a dimension of ``n``.

    Examples
    --------
    >>> chunk_span(5, 9, 4, 10)
    (4, 10)
    >>> chunk_span(0, 4, 4, 10)
    (0, 4)
    """
    return (start // chunk) * chunk, min(n, -(-stop // chunk) * chunk)


def touched_bytes(
    shape: Sequence[int],
    chunks: Sequence[int] | None,
    itemsize: int,
    axis: int,
    start: int,
    stop: int,
) -> int:
    """Bytes of the chunks a slab ``[start, stop)`` along ``axis`` (all of the others) touches.

    Examples
    --------
    >>> touched_bytes((4, 8), (4, 4), 4, 1, 1, 3)   # one column-chunk of 4 x 4
    64
    >>> touched_bytes((4, 8), None, 4, 1, 1, 3)     # contiguous: only the slab
    32
    """
    other = int(np.prod([s for i, s in enumerate(shape) if i != axis], dtype=np.int64))
    if not chunks:
        return int(other * (stop - start) * itemsize)
    a, b = chunk_span(start, stop, int(chunks[axis]), int(shape[axis]))
    padded = [
        -(-int(s) // int(c)) * int(c) for i, (s, c) in enumerate(zip(shape, chunks, strict=True))
    ]
    other = int(np.prod([s for i, s in enumerate(padded) if i != axis], dtype=np.int64))
    return int(other * (b - a) * itemsize)


def is_aligned(ranges: Sequence[tuple[int, int]], chunk: int | None, n: int) -> bool:
    """Whether every range starts on a chunk boundary and stops on one (or at the end).

    Examples
    --------
    >>> is_aligned([(0, 4), (4, 8), (8, 10)], 4, 10), is_aligned([(0, 2), (2, 4)], 4, 4)
    (True, False)
    """
    if not chunk:
        return True
    return all(a % chunk == 0 and (b % chunk == 0 or b == n) for a, b in ranges)


def plan_reads(
    shape: Sequence[int],
    chunks: Sequence[int] | None,
    itemsize: int,
    axis: int,
    ranges: Sequence[tuple[int, int]],
    *,
    passes: int = 1,
    compressed: bool = True,
    band_bytes: int = DEFAULT_BAND_BYTES,
    scratch_bytes: int | None = None,
) -> ReadPlan:
    """Choose how to read the blocks ``ranges`` along ``axis`` in ``passes`` passes.

    Parameters
    ----------
    shape, chunks, itemsize
        The stored variable (``chunks`` ``None``: contiguous).
    axis
        The iterated dimension.
    ranges
        The blocks ``(start, stop)`` a pass reads, in order.
    passes
        Passes that read the file (a fit that keeps the decoded matrix in
        memory after its first pass reads it once).
    compressed
        Whether the chunks are filtered (deflate, lzf, ...).
    band_bytes
        Most memory one band may take; bands larger than this are not an option.
    scratch_bytes
        Free disk space for a scratch copy (``None``: unknown, assumed enough;
        0: no scratch copy).

    Returns
    -------
    ReadPlan

    Examples
    --------
    >>> img = (13, 13, 3, 128, 128)          # one chunk per image, read in 8-row blocks
    >>> rows = [(y, y + 8) for y in range(0, 128, 8)]
    >>> plan_reads(img, (1, 1, 3, 128, 128), 4, 3, rows, passes=2).mode
    'bands'
    >>> plan_reads(img, (13, 13, 3, 8, 128), 4, 3, rows, passes=2).mode
    'aligned'
    >>> plan_reads(img, (1, 1, 3, 128, 128), 4, 3, rows, passes=30, band_bytes=2**20).mode
    'scratch'
    """
    n = int(shape[axis])
    total = int(np.prod(shape, dtype=np.int64)) * itemsize
    chunk = int(chunks[axis]) if chunks else None
    if chunks is None:
        return ReadPlan("aligned", reason="contiguous")
    w = READ_WEIGHT["compressed" if compressed else "uncompressed"]
    size = int(np.prod(chunks, dtype=np.int64)) * itemsize
    n_chunks = int(np.prod([-(-s // c) for s, c in zip(shape, chunks, strict=True)]))
    once = total * w + n_chunks * CHUNK_OVERHEAD_BYTES  # every chunk read once
    costs: dict[str, float] = {}
    if is_aligned(ranges, chunk, n):
        costs["aligned"] = passes * once
        band, one_band = 0, 0
    else:
        per_pass = sum(touched_bytes(shape, chunks, itemsize, axis, a, b) for a, b in ranges)
        costs["direct"] = passes * per_pass * (w + CHUNK_OVERHEAD_BYTES / size)
        # a band: the chunk-aligned span of the widest block (at least one chunk)
        spans = [chunk_span(a, b, chunk, n) for a, b in ranges]
        band = max(b - a for a, b in spans)
        one_band = touched_bytes(shape, chunks, itemsize, axis, 0, band)
        if one_band <= band_bytes:
            costs["bands"] = passes * once
    if scratch_bytes is None or scratch_bytes >= total:
        scratch = once + total * (SCRATCH_WRITE_WEIGHT + passes * READ_WEIGHT["scratch"])
        if scratch < SCRATCH_MARGIN * min(costs.values()):
            costs["scratch"] = scratch
    mode = min(costs, key=lambda k: costs[k])
    worst = max(costs.values())
    reason = {
        "aligned": "blocks are chunk-aligned",
        "direct": "no band fits memory and no scratch space: blocks read across chunks",
        "bands": f"chunk-aligned bands of {band} along the axis ({one_band / 2**20:.0f} MiB)",
        "scratch": f"one rechunk of {n_chunks} chunks to a block-major scratch copy",
    }[mode]
    if worst > costs[mode]:
        reason += f"; estimated {worst / costs[mode]:.1f}x cheaper than the alternative"
    return ReadPlan(mode, band if mode == "bands" else 0, one_band, costs, reason)


#: Most bytes one read of :func:`rechunk_to_scratch` takes from the source.
RECHUNK_READ_BYTES = 16 * 2**20


def _read_steps(
    shape: Sequence[int], chunks: Sequence[int], itemsize: int, limit: int
) -> list[int]:
    """Chunk-aligned read extents: whole chunks, widened from the last axis up to ``limit``."""
    steps = [int(c) for c in chunks]
    for i in range(len(shape) - 1, -1, -1):
        rest = int(np.prod(steps[:i] + steps[i + 1 :], dtype=np.int64)) * itemsize
        fit = max(1, limit // max(rest, 1))
        steps[i] = int(min(shape[i], max(steps[i], (fit // steps[i]) * steps[i])))
        if steps[i] < shape[i]:
            break
    return steps


def rechunk_to_scratch(
    path: Any,
    group: str,
    variable: str,
    dim: str,
    scratch_path: Any,
    *,
    progress: Any = None,
) -> dict[str, Any]:
    """Copy ``group/variable`` once into a raw ``.npy`` file with ``dim`` first (block-major).

    The source is read in chunk-aligned pieces (each chunk decompressed once,
    at most :data:`RECHUNK_READ_BYTES` a read) through
    :func:`formats.blocks.iter_blocks`; a slab along ``dim`` of the copy is then
    one contiguous read (``numpy.load(scratch_path, mmap_mode="r")[a:b]``, then
    move axis 0 back to where ``dim`` is). float16 bits are stored as float16.

    Parameters
    ----------
    path, group, variable
        The stored variable.
    dim
        Dimension that becomes the first (slowest) axis of the copy.
    scratch_path
        The ``.npy`` file to write (replaced). A failed copy removes it.
    progress
        Optional :class:`~formats.progress.Progress`: an event per read.

    Returns
    -------
    dict
        ``{"path", "dims", "shape", "bytes", "reads"}`` of the copy (``dims`` in the copy's order).

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats import store
    >>> from cgstore.formats.schemas import btf
    >>> a = np.arange(2 * 2 * 1 * 6 * 4, dtype=np.float32).reshape(2, 2, 1, 6, 4)
    >>> d = tempfile.mkdtemp()
    >>> with store.create(os.path.join(d, "s.h5")) as st:
    ...     st.write_dataset("btf/a", btf.from_numpy(a, [0, 1], [0, 0], [0, 1], [0, 0],
    ...                      channel=["Y"]), chunks={"light": 1, "view": 1, "y": 6, "x": 4})
    >>> info = rechunk_to_scratch(os.path.join(d, "s.h5"), "btf/a", "reflectance", "y",
    ...                           os.path.join(d, "s.npy"))
    >>> copy = np.load(info["path"], mmap_mode="r")
    >>> bool(np.array_equal(np.moveaxis(copy[1:3], 0, 3), a[:, :, :, 1:3]))
    True
    """
    import os

    from .blocks import iter_blocks, variable_info
    from .progress import notify

    info = variable_info(path, group, variable)
    dims, shape = list(info["dims"]), [int(s) for s in info["shape"]]
    axis = dims.index(dim)
    dtype = np.dtype(info["dtype"])
    chunks = info["chunks"] or tuple(shape)
    steps = _read_steps(shape, chunks, dtype.itemsize, RECHUNK_READ_BYTES)
    out_shape = [shape[axis]] + [s for i, s in enumerate(shape) if i != axis]
    scratch_path = os.fspath(scratch_path)
    # walk the iterated dim inside iter_blocks; every other dim is a grid of aligned slices
    others = [i for i in range(len(shape)) if i != axis]
    grid = [range(0, shape[i], steps[i]) for i in others]
    reads = 0
    out = np.lib.format.open_memmap(scratch_path, mode="w+", dtype=dtype, shape=tuple(out_shape))
    try:
        import itertools

        for origin in itertools.product(*grid):
            sel = {
                dims[i]: slice(o, min(o + steps[i], shape[i]))
                for i, o in zip(others, origin, strict=True)
            }
            for blk in iter_blocks(path, group, variable, dim, length=steps[axis], selection=sel):
                key = (slice(blk.start, blk.stop), *(sel[dims[i]] for i in others))
                out[key] = np.moveaxis(blk.data, axis, 0)
                reads += 1
            notify(progress, f"rechunk {reads} reads", advance=1)
        out.flush()
    except BaseException:
        del out
        with _suppress():
            os.remove(scratch_path)
        raise
    del out
    names = [dims[axis]] + [dims[i] for i in others]
    nbytes = int(np.prod(out_shape, dtype=np.int64)) * dtype.itemsize
    return {
        "path": scratch_path,
        "dims": names,
        "shape": out_shape,
        "bytes": nbytes,
        "reads": reads,
    }


def _suppress() -> Any:
    import contextlib

    return contextlib.suppress(OSError)

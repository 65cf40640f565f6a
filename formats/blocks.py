"""Block iteration over stored variables: the primitive of every out-of-core algorithm.

A block is a slab of a stored variable along one dimension, aligned with the
HDF5 chunks and bounded in bytes, e.g. all rows x 4096 texels of a BTF. Work
is written as passes over blocks; only small results travel between them.
Functions take a *path* (not an open handle), so Dask workers can run them by
reopening the file themselves.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import SchemaError, where

#: Default upper bound of one block, bytes.
DEFAULT_BLOCK_BYTES = 64 * 2**20


@dataclass(frozen=True)
class Block:
    """One block: its position along the iterated dimension and its data."""

    start: int
    stop: int
    data: np.ndarray


def block_length(
    shape: tuple[int, ...],
    axis: int,
    itemsize: int,
    chunk: int | None,
    *,
    max_bytes: int = DEFAULT_BLOCK_BYTES,
    length: int | None = None,
) -> int:
    """Length along ``axis`` of blocks of a variable.

    An explicit ``length`` wins. Otherwise the largest multiple of the chunk
    length whose block fits in ``max_bytes`` (at least one chunk, or one index
    when the variable is contiguous).

    Examples
    --------
    >>> block_length((100, 1000), 0, 4, 8, max_bytes=40_000)
    8
    >>> block_length((100, 1000), 0, 4, 8, max_bytes=400_000)
    96
    """
    if length is not None:
        if length < 1:
            raise ValueError(f"block length must be >= 1, got {length}")
        return int(length)
    per_index = itemsize * int(
        np.prod([s for i, s in enumerate(shape) if i != axis], dtype=np.int64)
    )
    fits = max(1, max_bytes // max(per_index, 1))
    if chunk:
        return int(max(chunk, (fits // chunk) * chunk))
    return int(fits)


def iter_blocks(
    path: str | os.PathLike,
    group: str,
    variable: str,
    dim: str,
    *,
    length: int | None = None,
    max_bytes: int = DEFAULT_BLOCK_BYTES,
    start: int = 0,
    stop: int | None = None,
    selection: dict[str, Any] | None = None,
) -> Iterator[Block]:
    """Yield consecutive blocks of ``group/variable`` along ``dim``.

    float16 stored as uint16 bits (``half="bits"`` of the store writer) is
    returned as float16.

    Parameters
    ----------
    path
        Store file.
    group, variable
        Dataset group and variable name.
    dim
        Dimension to walk along.
    length
        Block length along ``dim``; default: chunk-aligned, at most ``max_bytes``.
    max_bytes
        Bound of one block (before ``selection``).
    start, stop
        Range along ``dim`` to walk (default: all).
    selection
        Fixed indices or slices of other dimensions (e.g. ``{"channel": 0}``),
        read only where they fall (lazy partial reads).

    Yields
    ------
    Block
        ``data`` keeps ``dim`` (and every non-integer-selected dimension) in
        storage order.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats import store
    >>> from cgstore.formats.schemas import btf
    >>> ds = btf.from_numpy(np.ones((2, 2, 3, 8, 4), np.float32), [0, 1], [0, 0], [0, 1], [0, 0])
    >>> p = os.path.join(tempfile.mkdtemp(), "s.h5")
    >>> with store.create(p) as st:
    ...     st.write_dataset("btf/a", ds, chunks={"y": 2})
    >>> [(b.start, b.stop) for b in iter_blocks(p, "btf/a", "reflectance", "y", length=3)]
    [(0, 3), (3, 6), (6, 8)]
    """
    from .storage import open_variable
    from .store import is_half_bits

    group = "/" + group.strip("/")
    with open_variable(path, group, variable) as (dset, dims):  # HDF5 or Zarr, path or URL
        if dim not in dims:
            raise SchemaError(
                f"{where(path, group, variable)}: has dims ({', '.join(dims)}), not {dim!r}"
            )
        axis = dims.index(dim)
        n = dset.shape[axis]
        stop = n if stop is None else min(stop, n)
        chunk = dset.chunks[axis] if dset.chunks else None
        step = block_length(
            dset.shape, axis, dset.dtype.itemsize, chunk, max_bytes=max_bytes, length=length
        )
        half = is_half_bits(dset.dtype, dset.attrs)  # float16 stored as bits: decoded
        fixed: list[Any] = [slice(None)] * dset.ndim
        for name, sel in (selection or {}).items():
            if name not in dims:
                raise SchemaError(
                    f"{where(path, group, variable)}: cannot select {name!r}; "
                    f"dims are ({', '.join(dims)})"
                )
            if name == dim:
                raise SchemaError(
                    f"{where(path, group, variable)}: {name!r} is the iterated "
                    "dimension; use start/stop"
                )
            fixed[dims.index(name)] = sel
        # first block ends on a chunk boundary so later reads stay chunk-aligned
        pos = start
        while pos < stop:
            end = min(stop, (pos // step + 1) * step) if length is None else min(stop, pos + step)
            key = list(fixed)
            key[axis] = slice(pos, end)
            data = dset[tuple(key)]
            yield Block(pos, end, data.view(np.float16) if half else data)
            pos = end


def _dim_names(dset: Any) -> list[str]:
    names = []
    for i, scales in enumerate(dset.dims):
        if len(scales):
            name = scales[0].name.rsplit("/", 1)[-1]
        else:
            name = f"dim_{i}"
        names.append(name)
    return names


def variable_info(path: str | os.PathLike, group: str, variable: str) -> dict[str, Any]:
    """Dims, shape, dtype (float16 for float16 bits), chunks and filter of a stored variable.

    ``compression`` is the chunks' compression filter (e.g. ``"gzip"``, or the Zarr
    compressor's name), ``None`` when they are stored raw (see
    :func:`formats.layout.plan_reads`).
    """
    from .storage import open_variable
    from .store import is_half_bits

    with open_variable(path, group, variable) as (dset, dims):  # HDF5 or Zarr, path or URL
        return {
            "dims": tuple(dims),
            "shape": tuple(dset.shape),
            "dtype": np.dtype(np.float16) if is_half_bits(dset.dtype, dset.attrs) else dset.dtype,
            "chunks": dset.chunks,
            "compression": _compression_of(dset),
        }


def _compression_of(dset: Any) -> str | None:
    """The compression filter of an h5py dataset or the first compressor of a Zarr array."""
    if hasattr(dset, "compression"):  # h5py
        return dset.compression
    compressors = getattr(dset, "compressors", None) or ()
    return type(compressors[0]).__name__.lower() if compressors else None

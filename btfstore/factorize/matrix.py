"""The BTF matrix view of a stored ``btf`` dataset, read in column blocks.

``reflectance(light, view, channel, y, x)`` is the paper's matrix B: rows
stack ``(light, view, channel)`` in C order, columns stack ``(y, x)`` (column
``j`` is texel ``(j // nx, j % nx)``). A *column block* is all rows x a run of
whole texel rows ``y0:y1``, read with :func:`formats.blocks.iter_blocks`.

A :class:`BTFMatrix` is a small, picklable description (path, group,
channels, colour model): every block function takes it and opens the file
itself, so the same code runs in-process and on Dask workers.

Any stored layout reads without pathological re-decompression
(:mod:`formats.layout`): a block that starts and stops on the storage chunks
along ``y`` is read as it is; one that cuts across them (a BTF stored one chunk
per image, read a few texel rows at a time) is cut out of its chunk-aligned
*band*, the last band being kept per process (at most ``band_bytes``), so every
chunk is decompressed once per pass. Where no band fits,
:func:`prepared` rechunks the data once into a texel-row-major scratch copy
(``scratch``) when the cost model says that is cheaper.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cgstore.formats.blocks import iter_blocks, variable_info
from cgstore.formats.errors import NumericalError, ParameterError, where
from cgstore.formats.layout import DEFAULT_BAND_BYTES, ReadPlan, chunk_span
from cgstore.formats.storage import stat_store

from .block_cache import _BAND_CACHE, _BLOCK_CACHE


@dataclass(frozen=True)
class BTFMatrix:
    """A (possibly range-reduced, channel-selected) BTF matrix stored in a file.

    Parameters
    ----------
    path
        Store file.
    group
        Dataset group of kind ``btf``.
    channels
        Indices of the channels (after the colour model) that form the rows;
        ``None`` for all. One channel is a DFMF channel matrix; all is FMF.
    color_model
        Configuration of a :mod:`formats.color_models` coder applied along the
        channel axis before channels are selected (``None``: data as stored).
    rows_per_block
        Texel rows (``y``) per column block; ``None``: about ``max_bytes``.
    max_bytes
        Bound of one stored block when ``rows_per_block`` is ``None``.
    center
        Subtract ``row_mean`` from every column (centred models).
    row_mean
        (n,) float64 row means for ``center`` (see :func:`row_means`).
    cache
        Keep decoded blocks in this process between passes (see
        :func:`.block_cache.cache_fits`); iterative fits turn it on when the whole
        matrix fits their memory budget, so the data is read only once.
    band_bytes
        Most memory of a kept chunk-aligned band (stored dtype; see the module
        docstring); 0 reads blocks across chunks as they are.
    scratch
        A texel-row-major raw copy of the variable (``.npy``, from
        :func:`formats.layout.rechunk_to_scratch`) to read instead of the store.
    """

    path: str
    group: str
    channels: tuple[int, ...] | None = None
    color_model: dict[str, Any] | None = None
    rows_per_block: int | None = None
    max_bytes: int = 64 * 2**20
    variable: str = "reflectance"
    center: bool = False
    row_mean: np.ndarray | None = field(default=None, compare=False, repr=False)
    cache: bool = False
    band_bytes: int = DEFAULT_BAND_BYTES
    scratch: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", os.fspath(self.path))
        object.__setattr__(self, "group", "/" + self.group.strip("/"))
        info = variable_info(self.path, self.group, self.variable)
        expected = ("light", "view", "channel", "y", "x")
        if tuple(info["dims"]) != expected:
            raise ParameterError(
                f"{where(self.path, self.group, self.variable)}: expected dims "
                f"{expected}, found {tuple(info['dims'])}"
            )
        object.__setattr__(self, "_shape5", tuple(int(s) for s in info["shape"]))
        object.__setattr__(self, "_chunks", info["chunks"])
        object.__setattr__(self, "_itemsize", np.dtype(info["dtype"]).itemsize)
        object.__setattr__(self, "_compression", info.get("compression"))
        nc = self._shape5[2]
        if self.channels is not None:
            bad = [c for c in self.channels if not 0 <= c < nc]
            if bad:
                raise ParameterError(
                    f"{where(self.path, self.group, self.variable)}: channel indices {bad} "
                    f"out of range 0..{nc - 1}"
                )
        if self.rows_per_block is None:
            per_row = 4 * int(np.prod(self._shape5)) // max(self._shape5[3], 1)
            rows = max(1, self.max_bytes // max(per_row, 1))
            cy = self.y_chunk
            if cy and rows >= cy:
                rows = (rows // cy) * cy  # blocks on chunk boundaries
            object.__setattr__(self, "rows_per_block", int(min(rows, self._shape5[3])))

    # ------------------------------------------------------------------ shape
    @property
    def shape5(self) -> tuple[int, int, int, int, int]:
        """Stored (light, view, channel, y, x)."""
        return self._shape5  # type: ignore[attr-defined]

    @property
    def chunks(self) -> tuple[int, ...] | None:
        """Storage chunks of the variable (``None``: contiguous)."""
        return self._chunks  # type: ignore[attr-defined]

    @property
    def y_chunk(self) -> int | None:
        """Chunk length along ``y`` (``None``: contiguous)."""
        return int(self.chunks[3]) if self.chunks else None

    @property
    def stored_itemsize(self) -> int:
        """Bytes per stored value."""
        return self._itemsize  # type: ignore[attr-defined]

    @property
    def compressed(self) -> bool:
        """Whether the stored chunks are compressed."""
        return self._compression is not None  # type: ignore[attr-defined]

    @property
    def n_channels(self) -> int:
        """Channels in the rows."""
        return len(self.channels) if self.channels is not None else self.shape5[2]

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) = (light * view * channels, y * x)."""
        nl, nv, _, ny, nx = self.shape5
        return (nl * nv * self.n_channels, ny * nx)

    def with_(self, **changes: Any) -> BTFMatrix:
        """A copy with some fields changed."""
        from dataclasses import replace

        return replace(self, **changes)

    def block_ranges(self) -> list[tuple[int, int]]:
        """Texel-row ranges ``(y0, y1)`` of the column blocks, in order."""
        ny = self.shape5[3]
        step = int(self.rows_per_block or ny)
        return [(y0, min(ny, y0 + step)) for y0 in range(0, ny, step)]

    def column_range(self, y0: int, y1: int) -> tuple[int, int]:
        """Matrix columns of texel rows ``y0:y1``."""
        nx = self.shape5[4]
        return (y0 * nx, y1 * nx)

    # ------------------------------------------------------------------ reading
    def read(self, y0: int, y1: int, dtype: Any = np.float64) -> np.ndarray:
        """Column block of texel rows ``y0:y1`` as an (n, (y1 - y0) * nx) array (see ``_read``)."""
        if not self.cache:
            return self._read(y0, y1, dtype)
        key = (self._cache_key(), y0, y1, np.dtype(dtype).str)
        block = _BLOCK_CACHE.get(key)
        if block is None:
            block = self._read(y0, y1, dtype)
            block.setflags(write=False)
            _BLOCK_CACHE[key] = block
        return block

    def _cache_key(self) -> tuple:
        mean = None if self.row_mean is None else hash(self.row_mean.tobytes())
        return (
            *self._file_key(),
            self.channels,
            repr(self.color_model),
            self.center,
            mean,
        )

    def _read(self, y0: int, y1: int, dtype: Any = np.float64) -> np.ndarray:
        """Column block of texel rows ``y0:y1`` as an (n, (y1 - y0) * nx) array.

        Raises
        ------
        NumericalError
            The block (after range reduction) holds NaN or Inf; the message
            names the file, group, variable and the texel rows.
        """
        data = self._stored(y0, y1)
        if self.color_model is not None:
            from cgstore.formats.color_models import color_model_from_config

            model = color_model_from_config(self.color_model)
            self._say_negatives(model, data, y0, y1)
            data = model.encode(data.astype(np.float64, copy=False), axis=2)
        if self.channels is not None:
            data = data[:, :, list(self.channels)]
        nl, nv, nc, by, nx = data.shape
        block = np.asarray(data, dtype=dtype).reshape(nl * nv * nc, by * nx)
        if not np.isfinite(block).all():
            bad = np.argwhere(~np.isfinite(block))[0]
            raise NumericalError(
                f"{where(self.path, self.group, self.variable)}: column block y {y0}:{y1} "
                f"(columns {y0 * nx}:{y1 * nx}) holds NaN or Inf, first at row {bad[0]}, "
                f"texel (y={y0 + bad[1] // nx}, x={bad[1] % nx}); the fit needs finite data"
            )
        if self.center:
            if self.row_mean is None:
                raise ValueError(
                    "center=True needs row_mean (see btfstore.factorize.matrix.row_means)"
                )
            block = block - self.row_mean[:, None]
        return block

    def _stored(self, y0: int, y1: int) -> np.ndarray:
        """Stored values of texel rows ``y0:y1``, (light, view, channel, y1 - y0, x)."""
        if self.scratch is not None:
            copy = np.load(self.scratch, mmap_mode="r")  # (y, light, view, channel, x)
            return np.moveaxis(np.asarray(copy[y0:y1]), 0, 3)
        ny, cy = self.shape5[3], self.y_chunk
        a, b = chunk_span(y0, y1, cy, ny) if cy else (y0, y1)
        if (a, b) == (y0, y1) or not self.band_bytes or self._band_nbytes(a, b) > self.band_bytes:
            return self._slab(y0, y1)
        key = (self._file_key(), a, b)
        band = _BAND_CACHE.get(key)
        if band is None:
            _BAND_CACHE.clear()  # one band per process: blocks are visited in order
            band = self._slab(a, b)
            band.setflags(write=False)
            _BAND_CACHE[key] = band
        return band[:, :, :, y0 - a : y1 - a]

    def _band_nbytes(self, a: int, b: int) -> int:
        nl, nv, nc, _, nx = self.shape5
        return nl * nv * nc * (b - a) * nx * self.stored_itemsize

    def _slab(self, y0: int, y1: int) -> np.ndarray:
        parts = [
            b.data
            for b in iter_blocks(
                self.path,
                self.group,
                self.variable,
                "y",
                start=y0,
                stop=y1,
                length=max(1, y1 - y0),
            )
        ]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=3)

    def _file_key(self) -> tuple:
        st = stat_store(self.path)  # HDF5 file, Zarr directory or URL
        return (self.path, st.st_mtime_ns, st.st_size, self.group, self.variable)

    def _say_negatives(self, model: Any, data: np.ndarray, y0: int, y1: int) -> None:
        """Warn (once per variable and process) when a log model will lose negative values."""
        count = model.negative_inputs(data)
        key = (str(self.path), self.group, self.variable)
        if not count or key in _NEGATIVES_SAID:
            return
        import warnings

        _NEGATIVES_SAID.add(key)
        warnings.warn(
            f"{where(self.path, self.group, self.variable)}: {count} of {data.size} values in "
            f"texel rows y {y0}:{y1} are negative; the log colour model {model.name!r} stores "
            "them as log(eps) (sign and size lost; later blocks may hold more); clip them or "
            "choose a linear colour model (rgb, yuv)",
            RuntimeWarning,
            stacklevel=3,
        )


#: (file, group, variable) whose negative values were already reported, per process.
_NEGATIVES_SAID: set[tuple[str, str | None, str]] = set()


def block_sums(matrix: BTFMatrix, y0: int, y1: int) -> tuple[np.ndarray, float, int]:
    """Row sums (n,), squared Frobenius norm and column count of one block (float64)."""
    b = matrix.with_(center=False).read(y0, y1)
    return b.sum(axis=1), float(np.einsum("ij,ij->", b, b)), b.shape[1]


def row_means(matrix: BTFMatrix, runner: Any = None) -> np.ndarray:
    """(n,) float64 row means over every column, in one pass."""
    from .distributed import get_runner

    runner = runner or get_runner()
    sums, _, count = runner.map_reduce(block_sums, matrix, matrix.block_ranges())
    return sums / max(count, 1)


@contextlib.contextmanager
def prepared(
    matrix: BTFMatrix,
    passes: int,
    *,
    scratch_dir: str | os.PathLike | None = None,
    runner: Any = None,
    progress: Any = None,
) -> Iterator[tuple[BTFMatrix, ReadPlan]]:
    """The matrix to read ``passes`` times in its blocks, and the read plan chosen for it.

    The cost model (:func:`formats.layout.plan_reads`) picks chunk-aligned
    blocks, chunk-aligned bands (the matrix view's default when a band fits
    ``matrix.band_bytes``) or a one-time rechunk into a texel-row-major scratch
    copy in ``scratch_dir`` (default: the system's temporary folder in-process,
    the source's folder on a Dask cluster, whose workers must see it), removed
    on exit. ``progress`` gets an event naming the plan (and the rechunk's reads).

    Yields
    ------
    (BTFMatrix, ReadPlan)
    """
    import shutil
    import tempfile

    from cgstore.formats.layout import plan_reads, rechunk_to_scratch
    from cgstore.formats.progress import notify

    if matrix.scratch is not None:
        yield matrix, ReadPlan("scratch", reason="reads an existing scratch copy")
        return
    dask = getattr(runner, "name", "in-process") == "dask"
    folder = os.fspath(
        scratch_dir or (os.path.dirname(matrix.path) if dask else tempfile.gettempdir())
    )
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        free = 0
    plan = plan_reads(
        (*matrix.shape5,),
        matrix.chunks,
        matrix.stored_itemsize,
        3,
        matrix.block_ranges(),
        passes=max(1, int(passes)),
        compressed=matrix.compressed,
        band_bytes=matrix.band_bytes,
        scratch_bytes=free,
    )
    notify(progress, f"read plan: {plan.mode} ({plan.reason})")
    if plan.mode != "scratch":
        yield (matrix.with_(band_bytes=0) if plan.mode == "direct" else matrix), plan
        return
    fd, scratch = tempfile.mkstemp(prefix=".cgstore-scratch-", suffix=".npy", dir=folder)
    os.close(fd)
    try:
        rechunk_to_scratch(
            matrix.path, matrix.group, matrix.variable, "y", scratch, progress=progress
        )
        yield matrix.with_(scratch=scratch), plan
    finally:
        with contextlib.suppress(OSError):
            os.remove(scratch)

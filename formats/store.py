"""The cgstore store: netCDF-4/HDF5 files holding one validated dataset per group.

Every axis of every variable is a netCDF dimension scale (written through
h5netcdf), so ``ncdump``, netCDF4-python, ``xarray.open_dataset(...,
engine="h5netcdf")`` and our own ``engine="cgstore"`` open the files unchanged.

Writes are atomic: :func:`create` writes to a temporary file beside the target
and renames it into place only when everything is written. :func:`update`
adds or replaces groups of an existing store in place, at the cost of what it
writes: new groups are staged under a hidden group and published by moving
links (:mod:`cgstore.formats.inplace`), every overwritten byte of the old
file is journaled first (:mod:`cgstore.formats.journal`), and a killed update
is rolled back byte for byte by the next reader or writer (:func:`open_h5`);
HDF5 1.10 (SWMR) stores, and stores other processes hold open, are updated on
a copy. An exception (or a kill) half way leaves the previous file
byte-identical. :func:`append` streams frames into a store in place: each
append is flushed, so a killed run loses at most the frame being written.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import inplace, journal
from .boundary import reading
from .compression import DEFAULT_COMPRESSION, Compression, chunk_shape
from .errors import ParameterError, SchemaError, StoreError, where
from .inplace import pid_alive
from .journal import fsync_directory as _fsync_directory
from .schemas import KIND_ATTR, VERSION_ATTR, schema_of, validate

if TYPE_CHECKING:
    import h5netcdf
    import h5py
    import xarray as xr

#: Version of the store layout itself (root attribute ``cgstore_version``).
STORE_VERSION = 1
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
#: Variables up to this size (and not along an unlimited dim) are stored as one chunk.
SMALL_VARIABLE_BYTES = 2**20
#: How float16 variables are stored (``half=`` of :meth:`StoreWriter.write_dataset`).
HALF_ENCODINGS = ("float32", "bits")
#: Attribute marking a uint16 variable that holds float16 bits (``half="bits"``).
HALF_ATTR = "cgstore_dtype"


class HalfPrecisionWarning(UserWarning):
    """A store holds float16 as uint16 bits: only cgstore's readers decode them."""


def is_half_bits(dtype: Any, attrs: Mapping[str, Any]) -> bool:
    """Whether a stored variable (its dtype and attributes) holds float16 bits."""
    tag = attrs.get(HALF_ATTR)
    tag = tag.decode() if isinstance(tag, bytes) else tag
    return tag == "float16" and np.dtype(dtype) == np.uint16


# --------------------------------------------------------------------------- opening


def is_hdf5(path: str | os.PathLike) -> bool:
    """Whether ``path`` starts with the HDF5 signature (at 0 or a user block 512 * 2**k)."""
    try:
        with open(path, "rb") as fh:
            offset = 0
            while True:
                fh.seek(offset)
                if fh.read(8) == HDF5_MAGIC:
                    return True
                offset = 512 if offset == 0 else offset * 2
                if offset > os.fstat(fh.fileno()).st_size:
                    return False
    except OSError:
        return False


def open_h5(path: str | os.PathLike, mode: str = "r", **h5py_options: Any) -> h5py.File:
    """Open ``path`` with h5py, turning every failure into a :class:`StoreError`.

    ``h5py_options`` go to :class:`h5py.File` (e.g. ``swmr=True`` for a SWMR reader).
    """
    import h5py

    path = Path(path)
    if not path.exists():
        raise StoreError(f"{path}: no such file")
    if path.is_dir():
        raise StoreError(f"{path}: is a directory, expected an HDF5 store file")
    journal.recover(path)  # an in-place update killed half way is rolled back first
    if not is_hdf5(path):
        raise StoreError(
            f"{path}: not an HDF5 file (no HDF5 signature); is it a foreign format? "
            "try `cgstore convert` with --from"
        )
    try:
        return h5py.File(path, mode, **h5py_options)
    except OSError as exc:
        if getattr(exc, "errno", None) == 11 or "unable to lock file" in str(exc).lower():
            raise StoreError(
                f"{path}: is locked by another process (a writer or reader has it open); "
                "retry when it is done"
            ) from None
        raise StoreError(
            f"{path}: cannot be opened as HDF5, the file is truncated or damaged ({exc})"
        ) from None


@dataclass(frozen=True)
class DatasetInfo:
    """A dataset group found in a store."""

    group: str
    kind: str
    version: int


def list_datasets(path: str | os.PathLike | Any) -> list[DatasetInfo]:
    """Every group of ``path`` that carries a ``cgstore_kind`` attribute, in file order.

    Groups below a writer's hidden staging group (``/.cgstore-tmp-...``, see
    :mod:`cgstore.formats.inplace`) are never listed. ``path`` may also be an
    open :class:`h5py.File` (e.g. on a file-like object).
    """
    from .storage import list_non_hdf5_datasets

    if not hasattr(path, "visititems") and (other := list_non_hdf5_datasets(path)) is not None:
        return other  # a Zarr store or a reference file
    found: list[DatasetInfo] = []
    opened = contextlib.nullcontext(path) if hasattr(path, "visititems") else open_h5(path)
    with opened as f:

        def visit(name: str, obj: Any) -> None:
            if inplace.is_hidden(name):  # a writer's staging group (being written, or left)
                return
            if hasattr(obj, "keys") and KIND_ATTR in obj.attrs:
                kind = obj.attrs[KIND_ATTR]
                kind = kind.decode() if isinstance(kind, bytes) else str(kind)
                try:
                    version = int(np.asarray(obj.attrs.get(VERSION_ATTR, 0)).item())
                except (TypeError, ValueError):
                    version = 0
                found.append(DatasetInfo("/" + name, kind, version))

        try:
            f.visititems(visit)
        except (OSError, RuntimeError, KeyError) as exc:
            raise StoreError(
                f"{path}: the group tree cannot be read, the file is damaged ({exc})"
            ) from None
    return found


def resolve_group(path: str | os.PathLike | Any, group: str | None) -> str:
    """Normalise ``group``; with ``None``, the store's only dataset or an error listing them.

    ``path`` may also be an open :class:`h5py.File`.
    """
    infos = list_datasets(path)
    names = [i.group for i in infos]
    path = getattr(path, "filename", path)
    if group is None:
        if len(infos) == 1:
            return infos[0].group
        if not infos:
            raise StoreError(f"{path}: holds no cgstore dataset (no group with {KIND_ATTR})")
        raise StoreError(
            f"{path}: holds {len(infos)} datasets; choose one with --group: {', '.join(names)}"
        )
    group = "/" + group.strip("/")
    if group not in names:
        raise StoreError(
            f"{path}: no dataset group {group!r}; the store has {', '.join(names) or 'none'}"
        )
    return group


def open_dataset(path: str | os.PathLike, group: str | None = None, **kwargs: Any) -> xr.Dataset:
    """Open one dataset lazily through the ``cgstore`` xarray backend.

    Keyword arguments go to :func:`xarray.open_dataset` (e.g. ``chunks={}``
    for dask arrays aligned with the storage chunks).
    """
    import xarray as xr

    return xr.open_dataset(path, group=group, engine="cgstore", **kwargs)


# --------------------------------------------------------------------------- writing


def _check_target(path: Path, *, overwrite: bool) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise StoreError(f"{path}: cannot write, directory {parent} does not exist")
    if not parent.is_dir():
        raise StoreError(f"{path}: cannot write, {parent} is not a directory")
    if not os.access(parent, os.W_OK):
        raise StoreError(f"{path}: cannot write, directory {parent} is not writable")
    if path.is_dir():
        raise StoreError(f"{path}: is a directory, expected a file name")
    if path.exists() and not overwrite:
        raise StoreError(f"{path}: already exists; pass --force to replace it")


#: Age [s] after which a temporary file without a writer pid in its name counts as stale.
LEGACY_TEMP_MAX_AGE_S = 3600.0


_pid_alive = pid_alive


def remove_stale_temp_files(path: str | os.PathLike) -> list[Path]:
    """Delete temporary files that killed writers of ``path`` left behind; the deleted paths.

    A writer's temporary file is ``.NAME.PID-XXXXXXXX.tmp`` beside ``NAME``;
    it is stale when no process ``PID`` runs any more. Files of the older
    pattern ``.NAME.XXXXXXXX.tmp`` (no pid) count as stale once untouched for
    :data:`LEGACY_TEMP_MAX_AGE_S`. Nothing else is touched.
    """
    import re
    import time

    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(?:(?P<pid>\d+)-)?[0-9a-f]{{8}}\.tmp$")
    removed = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for entry in entries:
        m = pattern.match(entry.name)
        if m is None or not entry.is_file(follow_symlinks=False):
            continue
        if m["pid"] is not None:
            stale = not _pid_alive(int(m["pid"]))
        else:
            try:
                stale = time.time() - entry.stat().st_mtime > LEGACY_TEMP_MAX_AGE_S
            except OSError:
                continue
        if stale:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


@contextlib.contextmanager
def atomic_file(
    path: str | os.PathLike, *, overwrite: bool = False, copy_existing: bool = False
) -> Iterator[Path]:
    """Yield a temporary path that replaces ``path`` only if the block succeeds.

    Parameters
    ----------
    path
        Final file name.
    overwrite
        Allow replacing an existing file.
    copy_existing
        Start from a copy of the existing file (for in-place-looking updates).
    """
    path = Path(path)
    _check_target(path, overwrite=overwrite or copy_existing)
    remove_stale_temp_files(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
    try:
        if copy_existing and path.exists():
            shutil.copy2(path, tmp)
        yield tmp
        with open(tmp, "rb+") as fh:
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _fsync_directory(path.parent)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _h5_dtype(dtype: np.dtype) -> np.dtype:
    import h5py

    if np.dtype(dtype).kind in "USO":
        return h5py.string_dtype()
    return np.dtype(dtype)


def _coordinates_attrs(ds: Any) -> tuple[dict[str, str], str]:
    """CF ``coordinates`` attributes: per data variable, and the group-level remainder."""
    aux = [str(n) for n in ds.coords if n not in ds.dims]
    per_var: dict[str, str] = {}
    used: set[str] = set()
    for name, var in ds.data_vars.items():
        names = [c for c in aux if set(ds[c].dims) <= set(var.dims)]
        if names:
            per_var[str(name)] = " ".join(names)
            used.update(names)
    return per_var, " ".join(c for c in aux if c not in used)


def _write_array(
    target: Any,
    data: Any,
    chunks: tuple[int, ...],
    progress: Any,
    source: tuple[object, str] = ("<in memory>", "?"),
) -> None:
    """Write ``data`` (numpy, dask or lazy xarray data) into ``target`` in bounded memory.

    ``source`` is ``(file, variable)`` the lazy data is read from: a block that
    cannot be read (a damaged chunk) is reported with both and the block's index.
    """
    from dask.array import Array as DaskArray

    if isinstance(data, np.ndarray):
        if data.size:
            target[...] = data
        return
    if not isinstance(data, DaskArray):
        import dask.array as da

        data = da.from_array(data, chunks=chunks, asarray=True, lock=True)
    aligned = []
    for axis, (c, n) in enumerate(zip(chunks, data.shape, strict=True)):
        # keep dask blocks whole multiples of the storage chunks (no partial-chunk rewrites)
        block = max(c, (max(data.chunks[axis]) // c) * c) if data.chunks[axis] else c
        aligned.append(min(block, max(n, 1)))
    data = data.rechunk(tuple(aligned))
    import itertools

    starts = [np.cumsum((0,) + c[:-1]) for c in data.chunks]
    for idx in itertools.product(*(range(n) for n in data.numblocks)):
        at = ", ".join(
            f"{int(s[i])}:{int(s[i]) + c[i]}"
            for s, i, c in zip(starts, idx, data.chunks, strict=True)
        )
        if source[0] == "<in memory>":  # computed data: its errors are the caller's own
            block = np.asarray(data.blocks[idx].compute())
        else:
            with reading(source[0], f"reading variable {source[1]!r} block [{at}]"):
                block = np.asarray(data.blocks[idx].compute())
        sl = tuple(
            slice(int(s[i]), int(s[i]) + block.shape[a])
            for a, (s, i) in enumerate(zip(starts, idx, strict=True))
        )
        if block.dtype.kind in "U":
            block = block.astype(object)
        target[sl] = block
        if progress is not None:
            progress.update(block.nbytes)


def _check_text(values: Any, loc: str, source: object) -> None:
    """Refuse text HDF5 cannot store: not valid UTF-8 (surrogates from undecodable bytes) or NUL."""
    if isinstance(values, str):
        values = [values]
    elif isinstance(values, np.ndarray) and values.dtype.kind in "USO":
        values = values.ravel()
    else:
        return
    for value in values:
        if not isinstance(value, str):
            continue
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            problem = "is not valid Unicode"
        else:
            if "\0" not in value:
                continue
            problem = "holds a NUL character"
        raise SchemaError(
            f"{loc}: text {value[:60]!r} {problem} (read from {source}, whose bytes there do "
            "not decode as text); the source file is damaged"
        )


def _encode_half(ds: Any, half: str, location: str) -> xr.Dataset:
    """``ds`` with its float16 variables widened to float32 or turned into uint16 bits."""
    names = [n for n, v in ds.variables.items() if np.dtype(v.dtype) == np.float16]
    if not names:
        return ds
    ds = ds.copy()
    for name in names:
        var = ds.variables[name]
        if half == "float32":
            ds[name] = var.astype(np.float32)
        else:
            data = var.data
            bits = data.view(np.uint16)
            ds[name] = (var.dims, bits, {**var.attrs, HALF_ATTR: "float16"})
    if half == "bits":
        import warnings

        warnings.warn(
            f"{location}: {', '.join(map(str, names))} stored as float16 bits (uint16): "
            "netCDF-C, h5py and ParaView see integers; only engine='cgstore' decodes them",
            HalfPrecisionWarning,
            stacklevel=3,
        )
    return ds


class StoreWriter:
    """Writes validated datasets into an open store file (see :func:`create`)."""

    def __init__(
        self, h5nc: Any, path: Path, work_path: Path | None = None, libver: Libver = None
    ) -> None:
        self._file = h5nc
        self.path = path
        self._work_path = work_path or path
        self._libver = libver
        #: In-place updates: the open h5py file, its staging group and what is staged there.
        self._h5: h5py.File | None = None
        self._staging: str | None = None
        self._staged: list[inplace.Staged] = []
        self._next_index = 0

    def _flush(self) -> None:
        """Write everything to the file (h5netcdf's ``flush`` does not flush HDF5's caches)."""
        self._file.flush()
        self._file._h5file.flush()

    def _staged_group(self, group: str, *, replace: bool) -> h5netcdf.Group:
        """Create the group that will become ``group`` below the hidden staging group."""
        assert self._h5 is not None
        if inplace.is_hidden(group):
            raise StoreError(
                f"{where(self.path, group)}: names starting with {inplace.HIDDEN_PREFIX!r} "
                "are reserved for cgstore's staging groups"
            )
        earlier = [s for s in self._staged if s.target == group]
        if group in self._h5 or earlier:
            if not replace:
                raise StoreError(
                    f"{where(self.path, group)}: group already exists; pass --force to "
                    "replace it (other groups are kept)"
                )
            for item in earlier:  # written twice in one update: the last one wins
                self._staged.remove(item)
                del self._h5[item.new(self._staging or "")]
        if self._staging is None:
            self._staging = inplace.staging_name()
        item = inplace.Staged(group, self._next_index)
        self._next_index += 1
        self._staged.append(item)
        node = self._file
        for part in item.new(self._staging).strip("/").split("/"):
            node = node.groups[part] if part in node.groups else node.create_group(part)
        return node

    def _delete_group(self, group: str) -> None:
        import h5py

        self._file.close()
        with h5py.File(self._work_path, "a") as f:
            del f[group]
        # reopened with the same format bounds (a SWMR store keeps its HDF5 1.10 objects)
        self._file = _open_h5netcdf(self._work_path, "a", self._libver)

    def _group(self, group: str, *, replace: bool) -> h5netcdf.Group:
        parts = [p for p in group.strip("/").split("/") if p]
        if not parts:
            raise StoreError(
                f"{self.path}: datasets live in groups, not at the root; "
                "give a group such as 'btf/leather01'"
            )
        if self._h5 is not None:
            return self._staged_group(group, replace=replace)
        try:
            self._file[group]
        except KeyError:
            pass
        else:
            if not replace:
                raise StoreError(
                    f"{where(self.path, group)}: group already exists; pass --force to "
                    "replace it (other groups are kept)"
                )
            self._delete_group(group)
        node = self._file
        for part in parts:
            node = node.groups[part] if part in node.groups else node.create_group(part)
        return node

    def write_dataset(
        self,
        group: str,
        ds: Any,
        *,
        chunks: Mapping[str, int] | None = None,
        compression: Compression | str | None = None,
        replace: bool = False,
        progress: bool = False,
        half: str = "float32",
    ) -> None:
        """Validate ``ds`` against its schema and write it as ``group``.

        Parameters
        ----------
        group
            Group path, e.g. ``"btf/leather01"``.
        ds
            A dataset built by a kind's ``from_numpy`` (or read by a reader).
            Numpy, dask and lazily-opened data are all written block by block.
        chunks
            Chunk length per dimension, overriding the schema defaults.
        compression
            A :class:`Compression` or its text form; default gzip:4 + shuffle.
        replace
            Replace an existing group of that name.
        progress
            Show a progress bar (stderr, only on a terminal).
        half
            How float16 variables are stored. netCDF has no half type and
            netCDF-C (``ncdump``, netCDF4-python, xarray's default engine)
            crashes on HDF5 float16, so by default (``"float32"``) they are
            widened to float32, exactly. ``"bits"`` (opt-in, half the size)
            stores their IEEE binary16 bits as uint16 with the attribute
            ``cgstore_dtype = "float16"``: every reader opens the file, but only
            ``engine="cgstore"`` and :mod:`cgstore.formats.blocks` decode the
            values (others see integers); a :class:`HalfPrecisionWarning` says so.
        """
        from .progress import progress_bar

        group = "/" + group.strip("/")
        schema = schema_of(ds, file=self.path, group=group)
        validate(ds, schema, file=self.path, group=group)
        if half not in HALF_ENCODINGS:
            raise ParameterError(
                f"{where(self.path, group)}: half={half!r}; expected one of "
                f"{', '.join(HALF_ENCODINGS)}"
            )
        ds = _encode_half(ds, half, where(self.path, group))
        if isinstance(compression, str):
            compression = Compression.parse(compression)
        compression = compression or DEFAULT_COMPRESSION
        g = self._group(group, replace=replace)
        dims: dict[str, int | None] = {}
        for dim, size in ds.sizes.items():
            decl = schema.dim(str(dim))
            dims[str(dim)] = None if decl is not None and decl.unlimited else int(size)
        g.dimensions = dims
        unlimited = {d for d, s in dims.items() if s is None}
        if unlimited:
            for d in unlimited:
                g.resize_dimension(d, int(ds.sizes[d]))
        defaults = {str(d): schema.chunk_length(str(d)) for d in ds.dims}
        per_var_coords, group_coords = _coordinates_attrs(ds)
        total = sum(int(v.nbytes) for v in ds.variables.values())
        source = ds.encoding.get("source") or ds.attrs.get("source_file") or "<in memory>"
        with progress_bar(total, f"write {group}", enabled=progress, unit="B") as bar:
            names = [str(n) for n in ds.coords] + [str(n) for n in ds.data_vars]
            for name in names:
                var = ds.variables[name]
                vdims = tuple(map(str, var.dims))
                small = var.nbytes <= SMALL_VARIABLE_BYTES and not set(vdims) & unlimited
                cshape = chunk_shape(vdims, var.shape, {} if small else defaults, chunks)
                cshape = tuple(
                    (chunks or {}).get(d) or defaults.get(d) or c if d in unlimited else c
                    for d, c in zip(vdims, cshape, strict=True)
                )
                is_string = np.dtype(var.dtype).kind in "USO"
                opts: dict[str, Any] = {}
                if not is_string and var.ndim:
                    opts = compression.h5py_options()
                h5var = g.create_variable(
                    name,
                    vdims,
                    dtype=_h5_dtype(var.dtype),
                    chunks=cshape if var.ndim else None,
                    **opts,
                )
                attrs = dict(var.attrs)
                if name in per_var_coords:
                    attrs["coordinates"] = per_var_coords[name]
                for key, value in attrs.items():
                    _check_text(
                        value, f"{where(self.path, group, name)}: attribute {key!r}", source
                    )
                    h5var.attrs[key] = value
                data = var.data
                if is_string and isinstance(data, np.ndarray):
                    data = data.astype(object)
                    _check_text(data, where(self.path, group, name), source)
                if var.ndim == 0:
                    h5var[...] = np.asarray(data)
                else:
                    # fixed-size variables straight to h5py: h5netcdf's __setitem__ only adds
                    # the resizing of unlimited dimensions (and ~2 ms of Python per call)
                    target = h5var if set(vdims) & unlimited else h5var._h5ds
                    _write_array(target, data, cshape, bar, (source, name))
            for key, value in ds.attrs.items():
                _check_text(value, f"{where(self.path, group)}: attribute {key!r}", source)
                g.attrs[key] = value
            if group_coords:
                g.attrs["coordinates"] = group_coords

    def truncate(self, group: str, dim: str, length: int) -> int:
        """Cut every variable of ``group`` along unlimited ``dim`` to ``length``; returns it.

        The inverse of :meth:`append` for a resumed stream (frames after its
        last checkpoint are dropped). Growing is refused: that is an append.
        """
        g = self._unlimited_group(group, dim)
        n_old = g.dimensions[dim].size
        if not 0 <= int(length) <= n_old:
            raise SchemaError(
                f"{where(self.path, g.name)}: cannot truncate {dim!r} of length {n_old} "
                f"to {length}; expected 0 <= length <= {n_old}"
            )
        g.resize_dimension(dim, int(length))
        self._flush()
        return int(length)

    def _unlimited_group(self, group: str, dim: str) -> h5netcdf.Group:
        group = "/" + group.strip("/")
        try:
            g = self._file[group]
        except KeyError:
            raise StoreError(f"{where(self.path, group)}: no such group to append to") from None
        if dim not in g.dimensions or not g.dimensions[dim].isunlimited():
            raise SchemaError(f"{where(self.path, group)}: {dim!r} is not an unlimited dimension")
        return g

    def append(self, group: str, dim: str, arrays: Mapping[str, Any]) -> int:
        """Append along unlimited ``dim`` of ``group``; returns the new length.

        Every variable that has ``dim`` must be given, with matching trailing
        shapes; the file is flushed afterwards.
        """
        group = "/" + group.strip("/")
        g = self._unlimited_group(group, dim)
        n_old = g.dimensions[dim].size
        needed = sorted(n for n, v in g.variables.items() if dim in v.dimensions)
        missing = sorted(set(needed) - set(arrays))
        if missing:
            raise SchemaError(
                f"{where(self.path, group)}: append along {dim!r} needs values for "
                f"{', '.join(missing)}"
            )
        unknown = sorted(set(arrays) - set(needed))
        if unknown:
            raise SchemaError(
                f"{where(self.path, group)}: cannot append {', '.join(unknown)} "
                f"along {dim!r} (they do not have that dimension)"
            )
        counts = set()
        prepared = {}
        for name in needed:
            var = g.variables[name]
            arr = np.asarray(arrays[name])
            axis = var.dimensions.index(dim)
            expected = tuple(s for i, s in enumerate(var.shape) if i != axis)
            found = tuple(s for i, s in enumerate(arr.shape) if i != axis)
            if arr.ndim != var.ndim or found != expected:
                raise SchemaError(
                    f"{where(self.path, group, name)}: appended block has shape {arr.shape}, "
                    f"expected {dim!r} x {expected}"
                )
            counts.add(arr.shape[axis])
            prepared[name] = (axis, arr)
        if len(counts) != 1:
            raise SchemaError(
                f"{where(self.path, group)}: appended blocks disagree on the "
                f"length along {dim!r}: {sorted(counts)}"
            )
        n_new = n_old + counts.pop()
        g.resize_dimension(dim, n_new)
        for name, (axis, arr) in prepared.items():
            sl = [slice(None)] * arr.ndim
            sl[axis] = slice(n_old, n_new)
            g.variables[name][tuple(sl)] = arr
        self._flush()
        return n_new


Libver = str | tuple[str, str] | None


def _open_h5netcdf(path: Path, mode: str, libver: Libver = None) -> h5netcdf.File:
    import h5netcdf

    f = h5netcdf.File(path, mode, **({"libver": libver} if libver else {}))
    if mode == "w":
        f.attrs[VERSION_ATTR] = STORE_VERSION
        f.attrs["Conventions"] = "CF-1.10"
        f.attrs["history"] = "written by cgstore"
    return f


@contextlib.contextmanager
def _writer(work_path: Path, path: Path, mode: str, libver: Libver = None) -> Iterator[StoreWriter]:
    """A :class:`StoreWriter` on ``work_path`` (``path`` in messages), closed on exit."""
    writer = StoreWriter(_open_h5netcdf(work_path, mode, libver), path, work_path, libver)
    try:
        yield writer
    finally:
        writer._file.close()


@contextlib.contextmanager
def create(
    path: str | os.PathLike, *, overwrite: bool = False, libver: Libver = None
) -> Iterator[StoreWriter]:
    """Create a new store atomically.

    ``libver`` goes to :class:`h5py.File` (format bounds). The default keeps
    the earliest format every netCDF-4 library reads (HDF5 1.8 included);
    SWMR stores use :data:`cgstore.formats.swmr.SWMR_LIBVER` (HDF5 1.10, see
    :func:`cgstore.formats.swmr.create`). Avoid ``"latest"``: under an h5py
    built on HDF5 2.0 it writes objects HDF5 1.10 tools cannot read.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf
    >>> ds = btf.from_numpy(np.ones((2, 2, 3, 4, 4), np.float32), [0, 1], [0, 0], [0, 1], [0, 0])
    >>> path = os.path.join(tempfile.mkdtemp(), "s.h5")
    >>> with create(path) as st:
    ...     st.write_dataset("btf/ones", ds)
    >>> [d.group for d in list_datasets(path)]
    ['/btf/ones']
    """
    with (
        atomic_file(path, overwrite=overwrite) as tmp,
        _writer(tmp, Path(path), "w", libver) as st,
    ):
        yield st


#: How :func:`update` changes an existing store.
UPDATE_METHODS = ("auto", "in_place", "copy")


#: How the in-place writer opens the store (tests replace it to kill the writer mid-write).
_journaled_file = journal.JournaledFile


@contextlib.contextmanager
def _in_place(path: Path, fh: journal.JournaledFile) -> Iterator[StoreWriter]:
    """A :class:`StoreWriter` on the journaled store ``fh``: stage, publish, commit.

    On an exception the journal puts every byte back (the file is then
    byte-identical to what it was); a kill leaves the journal for the next
    reader or writer to do so (:func:`cgstore.formats.journal.recover`).
    """
    import h5netcdf
    import h5py

    committed = False
    try:
        h5 = h5py.File(fh, "r+")
        try:
            inplace.hold_metadata(h5)
            inplace.recover(h5, locked=True)
            writer = StoreWriter(h5netcdf.File(h5, "a"), path)
            writer._h5 = h5
            yield writer
            writer._file.close()  # the h5netcdf wrapper; the h5py file stays open
            if writer._staging is not None:
                h5.flush()
                inplace._checkpoint("staged")
                inplace.publish(h5, writer._staging, writer._staged)
        finally:
            h5.close()
        fh.commit()
        committed = True
        inplace._checkpoint("committed")
    finally:
        if not committed:
            with contextlib.suppress(OSError):
                fh.roll_back()
        fh.close()
        if not committed:
            journal.recover(path)  # if the roll-back above failed half way


def _choose_method(path: Path, method: str, libver: Libver) -> str:
    """``"in_place"``, ``"copy"`` or ``"repack"`` for an update of the existing store ``path``."""
    if method not in UPDATE_METHODS:
        raise ParameterError(
            f"{path}: method={method!r}; expected one of {', '.join(UPDATE_METHODS)}"
        )
    if method != "auto":
        return method
    if os.name != "posix":  # the journal and the locks are flock-based
        return "copy"
    if libver is not None or inplace.superblock_version(path) >= 3:
        # an HDF5 1.10 superblock keeps an "open for writing" flag that a killed
        # in-place writer would leave set (readers then refuse the file)
        return "copy"
    if inplace.needs_repack(inplace.storage_report(path)):
        return "repack"
    return "in_place"


@contextlib.contextmanager
def update(
    path: str | os.PathLike, *, libver: Libver = None, method: str = "auto"
) -> Iterator[StoreWriter]:
    """Add or replace datasets of an existing store; O(the datasets written) by default.

    Parameters
    ----------
    path
        Store file (created if missing).
    libver
        Format bounds of the objects written (see :func:`create`); given, the
        update works on a copy.
    method
        ``"auto"`` (default): in place for stores in the default (HDF5 1.8)
        format, on a copy for HDF5 1.10 (SWMR) stores, and a compact copy
        (:func:`repack`) when more than
        :data:`~cgstore.formats.inplace.REPACK_WASTE_FRACTION` of the file is
        space freed by replaced groups. ``"in_place"``: new groups are staged
        under a hidden group and their links moved to the final names at the
        end (:mod:`cgstore.formats.inplace`); a kill leaves every other group
        byte-identical. ``"copy"``: work on a copy renamed into place at the
        end; a kill leaves the whole file byte-identical, at the cost of
        copying it.

    While an HDF5 reader holds the file open (its lock), an in-place update
    falls back to a copy, holding a shared lock so no writer starts during
    it; while another writer holds it, a :class:`StoreError` says so.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf
    >>> ds = btf.from_numpy(np.ones((2, 2, 3, 4, 4), np.float32), [0, 1], [0, 0], [0, 1], [0, 0])
    >>> path = os.path.join(tempfile.mkdtemp(), "s.h5")
    >>> write_dataset(path, "btf/a", ds)
    '/btf/a'
    >>> with update(path) as st:
    ...     st.write_dataset("btf/b", ds)
    >>> [d.group for d in list_datasets(path)]
    ['/btf/a', '/btf/b']
    """
    path = Path(path)
    if not path.exists():
        with atomic_file(path) as tmp, _writer(tmp, path, "w", libver) as st:
            yield st
        return
    open_h5(path).close()  # refuse a damaged, foreign or write-locked file first
    chosen = _choose_method(path, method, libver)
    if chosen == "in_place":
        try:
            fh = _journaled_file(path)
        except BlockingIOError:
            chosen = "copy"  # readers hold the file: work on a copy beside it
        except OSError as exc:
            raise StoreError(f"{path}: cannot be opened for writing ({exc})") from None
        else:
            with _in_place(path, fh) as st:
                yield st
            return
    with inplace.shared_lock(path) as got:
        if not got:
            raise StoreError(f"{path}: is locked by another writer; retry when it is done")
        with atomic_file(path, overwrite=True, copy_existing=chosen == "copy") as tmp:
            if chosen == "repack":
                _repack_into(path, tmp)
            _recover_copy(tmp)
            with _writer(tmp, path, "a", libver) as st:
                yield st


def _recover_copy(work_path: Path) -> None:
    """Clean the staging groups of dead in-place writers in a copy of the store.

    The copy is made under a shared lock of the store, which no in-place
    writer can hold at the same time: every staging group in it is stale.
    """
    import h5py

    with h5py.File(work_path, "r") as f:
        stale = inplace.stale_staging_groups(f, locked=True)
    if stale:
        with h5py.File(work_path, "r+") as f:
            inplace.recover(f, locked=True)


def _repack_into(path: Path, work_path: Path) -> None:
    import h5py

    with h5py.File(path, "r") as src, h5py.File(work_path, "w", track_order=True) as dst:
        inplace.copy_visible(src, dst)


def repack(path: str | os.PathLike) -> tuple[inplace.StorageReport, inplace.StorageReport]:
    """Rewrite ``path`` compactly (atomically): the space of replaced groups is returned.

    Every visible group is copied as stored (no recompression); staging
    groups of killed writers are dropped. Returns the storage report before
    and after.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf
    >>> ds = btf.from_numpy(np.ones((2, 2, 3, 8, 8), np.float32), [0, 1], [0, 0], [0, 1], [0, 0])
    >>> path = os.path.join(tempfile.mkdtemp(), "s.h5")
    >>> for _ in range(3):
    ...     _ = write_dataset(path, "btf/a", ds, if_exists="replace_group")
    >>> before, after = repack(path)
    >>> after.file_bytes < before.file_bytes
    True
    """
    path = Path(path)
    open_h5(path).close()
    before = inplace.storage_report(path)
    with inplace.shared_lock(path) as got:
        if not got:
            raise StoreError(f"{path}: is locked by another writer; retry when it is done")
        with atomic_file(path, overwrite=True) as tmp:
            _repack_into(path, tmp)
    return before, inplace.storage_report(path)


@contextlib.contextmanager
def append(path: str | os.PathLike) -> Iterator[StoreWriter]:
    """Open an existing store in place for streaming appends (see :meth:`StoreWriter.append`)."""
    path = Path(path)
    open_h5(path).close()  # clear error for a missing, damaged or locked file
    with _writer(path, path, "a") as st:
        yield st


#: What :func:`write_dataset` does when the target already exists.
IF_EXISTS = ("fail", "replace_group", "replace_file")


def check_if_exists(path: Path, if_exists: str) -> bool:
    """Refuse an unknown ``if_exists`` (:class:`ParameterError`) or a foreign file ``path``
    under ``"fail"`` (:class:`StoreError`); return whether ``path`` is a file that is no store.
    """
    from .errors import ParameterError

    if if_exists not in IF_EXISTS:
        raise ParameterError(
            f"{path}: if_exists={if_exists!r}; expected one of {', '.join(IF_EXISTS)}"
        )
    foreign = path.is_file() and not is_hdf5(path)
    if foreign and if_exists == "fail":
        raise StoreError(
            f"{path}: already exists and is not an HDF5 store; pass --force to replace it"
        )
    return foreign


def write_datasets(
    path: str | os.PathLike,
    datasets: Mapping[str, Any] | Iterable[tuple[str, Any]],
    *,
    if_exists: str = "fail",
    chunks: Mapping[str, int] | None = None,
    compression: Compression | str | None = None,
    progress: bool = False,
    half: str = "float32",
) -> list[str]:
    """Write ``{group: dataset}`` into a new or existing store, atomically.

    The one way cgstore writes datasets: a new file is written beside the
    target and renamed into place when every group is written; groups of an
    existing store are added in place (:func:`update`). Either way a failure
    (or a kill) leaves the previous file byte-identical.

    Parameters
    ----------
    path
        Store file.
    datasets
        ``{group path: dataset}``, each validated against its kind's schema;
        or an iterable of ``(group, dataset)`` pairs, consumed one at a time
        (a generator keeps one dataset in memory).
    if_exists
        ``"fail"`` (default): create the file, or add the groups to an
        existing store; a group that already exists is an error naming
        ``--force``. ``"replace_group"``: replace those groups, keep every
        other group of the store (an existing file that is not an HDF5 store
        is replaced). ``"replace_file"``: recreate the file (every other group
        is dropped).
    chunks
        Chunk length per dimension (every group), overriding the schema defaults.
    compression
        A :class:`Compression` or its text form; default gzip:4 + shuffle.
    progress
        Progress bars (stderr, terminals only).
    half
        How float16 variables are stored: ``"float32"`` (default, exact, every
        netCDF reader) or ``"bits"`` (opt-in; see :meth:`StoreWriter.write_dataset`).

    Returns
    -------
    list of str
        The groups written (``"/btf/x"`` form).

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf
    >>> ds = btf.from_numpy(np.ones((2, 2, 3, 4, 4), np.float32), [0, 1], [0, 0], [0, 1], [0, 0])
    >>> path = os.path.join(tempfile.mkdtemp(), "s.h5")
    >>> write_datasets(path, {"btf/a": ds, "btf/b": ds})
    ['/btf/a', '/btf/b']
    >>> write_dataset(path, "btf/a", ds, if_exists="replace_group")
    '/btf/a'
    >>> [d.group for d in list_datasets(path)]
    ['/btf/a', '/btf/b']
    """
    from .storage import is_zarr

    if is_zarr(path):  # a Zarr v3 store: the same contract (see formats/zarr_store.py)
        from .zarr_store import write_datasets as write_zarr_datasets

        return write_zarr_datasets(
            path,
            datasets,
            if_exists=if_exists,
            chunks=chunks,
            compression=compression,
            progress=progress,
            half=half,
        )
    path = Path(path)
    foreign = check_if_exists(path, if_exists)
    if if_exists == "replace_file" or not path.exists() or foreign:
        ctx = create(path, overwrite=path.exists())
    else:
        ctx = update(path)
    items = datasets.items() if isinstance(datasets, Mapping) else datasets
    written = []
    with ctx as st:
        for group, ds in items:
            st.write_dataset(
                group,
                ds,
                chunks=chunks,
                compression=compression,
                replace=if_exists == "replace_group",
                progress=progress,
                half=half,
            )
            written.append("/" + group.strip("/"))
    return written


def write_dataset(
    path: str | os.PathLike,
    group: str,
    ds: Any,
    *,
    if_exists: str = "fail",
    chunks: Mapping[str, int] | None = None,
    compression: Compression | str | None = None,
    progress: bool = False,
    half: str = "float32",
) -> str:
    """Write one dataset as ``group`` of a new or existing store (see :func:`write_datasets`).

    Returns
    -------
    str
        The group written (``"/btf/x"`` form).
    """
    return write_datasets(
        path,
        {group: ds},
        if_exists=if_exists,
        chunks=chunks,
        compression=compression,
        progress=progress,
        half=half,
    )[0]

"""cgstore datasets in a Zarr v3 store: the same schemas, attributes, chunks and checks as HDF5.

A Zarr store is a directory (or an object-store prefix) with one group per
dataset (``btf/leather01``, ...), each carrying ``cgstore_kind`` and
``cgstore_version``; the root carries the store's ``cgstore_version``. Every
array names its dimensions (zarr v3 ``dimension_names``), so
``xarray.open_zarr(store, group=...)`` and ``xarray.open_datatree(store,
engine="zarr")`` read it without cgstore; the root ``zarr.json`` also holds
consolidated metadata (one read opens the tree).

Codecs: the HDF5 default gzip level 4 + shuffle becomes zarr's ``blosc`` codec
with ``cname="zlib"``, the same level and byte shuffle: the same deflate
stream over the same shuffled bytes (so about the same ratio), and ``blosc``
is one of the codecs of the Zarr v3 specification, which every zarr v3
implementation reads (a bare ``gzip`` codec would have no shuffle; numcodecs'
``shuffle`` filter is not in the specification). ``gzip:L:noshuffle`` is the
``gzip`` codec, ``lzf`` (an h5py-only filter) becomes blosc ``lz4`` with
shuffle, ``none`` no compressor. float16 follows the HDF5 store's policy
(``half="float32"`` by default, ``"bits"`` opt-in), so a store converts back
and forth to the same values and dtypes.

Writes publish atomically. Local: the new store, or the new groups of an
existing one, are written into a hidden staging directory beside the target
(``.NAME.PID-XXXXXXXX.tmp``) and renamed into place at the end (a replaced
group is first moved into the staging directory, restored from there if the
writer dies between the two renames); the root ``zarr.json`` is rewritten by
rename. Object stores: everything is written under a hidden staging prefix
beside the target, then copied: chunks first, array metadata next, each
group's ``zarr.json`` after its arrays and the root ``zarr.json`` last, so a
prefix without its ``zarr.json`` is never taken for a store or a group; the
staging prefix is deleted at the end.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import uuid
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .compression import DEFAULT_COMPRESSION, Compression, chunk_shape
from .errors import ParameterError, StoreError, where
from .storage import ZARR_JSON, filesystem, is_url, local_path, remote_error

#: Writer options (the same as the HDF5 store's, plus fsspec ``storage_options``).
OPTIONS = ("chunks", "compression", "progress", "half", "storage_options")


def codecs_for(compression: Compression, dtype: np.dtype) -> dict[str, Any]:
    """``compressors=`` for :func:`zarr.create_array` equivalent to the HDF5 ``compression``.

    Examples
    --------
    >>> (codec,) = codecs_for(Compression.parse("gzip:4"), np.dtype("float32"))["compressors"]
    >>> codec.cname.value, codec.clevel, codec.shuffle.value
    ('zlib', 4, 'shuffle')
    """
    from zarr.codecs import BloscCodec, GzipCodec

    dtype = np.dtype(dtype)
    if dtype.kind in "USOT":
        level = compression.level if compression.filter == "gzip" else 1
        return {"compressors": [] if compression.filter == "none" else [GzipCodec(level=level)]}
    shuffle = "shuffle" if compression.shuffle and dtype.itemsize > 1 else "noshuffle"
    if compression.filter == "none":
        return {"compressors": []}
    if compression.filter == "lzf":
        return {
            "compressors": [
                BloscCodec(cname="lz4", clevel=5, shuffle=shuffle, typesize=dtype.itemsize)
            ]
        }
    if shuffle == "noshuffle":
        return {"compressors": [GzipCodec(level=compression.level)]}
    return {
        "compressors": [
            BloscCodec(
                cname="zlib", clevel=compression.level, shuffle=shuffle, typesize=dtype.itemsize
            )
        ]
    }


def _json_value(value: Any) -> Any:
    """An attribute value as JSON (numpy scalars and arrays as numbers and lists)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray):
        return [_json_value(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_json_value(v) for v in value]
    return value


def _chunks(var: Any, schema: Any, chunks: Mapping[str, int] | None) -> tuple[int, ...]:
    """Chunk shape of ``var``, by the HDF5 store's rule (small variables one chunk)."""
    from .store import SMALL_VARIABLE_BYTES

    dims = tuple(map(str, var.dims))
    unlimited = {d for d in dims if (decl := schema.dim(d)) is not None and decl.unlimited}
    defaults = {d: schema.chunk_length(d) for d in dims}
    small = var.nbytes <= SMALL_VARIABLE_BYTES and not set(dims) & unlimited
    shape = chunk_shape(dims, var.shape, {} if small else defaults, chunks)
    return tuple(
        max(1, min((chunks or {}).get(d) or defaults.get(d) or c, max(n, 1)))
        if d in unlimited
        else c
        for d, c, n in zip(dims, shape, var.shape, strict=True)
    )


#: Bound of one block moved between stores by a conversion (a multiple of the chunks).
COPY_BLOCK_BYTES = 64 * 2**20


def copy_blocks(chunks: tuple[int, ...], shape: tuple[int, ...], itemsize: int) -> tuple[int, ...]:
    """Blocks of whole chunks up to :data:`COPY_BLOCK_BYTES`, grown from the last axis.

    One read per block instead of one per chunk (small chunks make per-chunk
    task overhead dominate a copy).

    Examples
    --------
    >>> copy_blocks((1, 1, 3, 32, 32), (13, 13, 3, 32, 32), 4)
    (13, 13, 3, 32, 32)
    """
    block = list(chunks)
    for axis in range(len(shape) - 1, -1, -1):
        rest = itemsize * int(np.prod([b for i, b in enumerate(block) if i != axis]))
        fits = max(1, COPY_BLOCK_BYTES // max(rest, 1))
        grown = min(shape[axis], max(chunks[axis], fits // chunks[axis] * chunks[axis]))
        block[axis] = max(1, grown)
        if grown < shape[axis]:
            break
    return tuple(block)


def _coarse(data: Any, chunks: tuple[int, ...]) -> Any:
    """Lazy (dask) ``data`` rechunked to :func:`copy_blocks` of ``chunks``; numpy as it is."""
    if not hasattr(data, "rechunk") or not data.ndim:
        return data
    return data.rechunk(copy_blocks(chunks, data.shape, data.dtype.itemsize))


def write_group(
    root: Any,
    group: str,
    ds: Any,
    *,
    label: str,
    chunks: Mapping[str, int] | None = None,
    compression: Compression | str | None = None,
    progress: bool = False,
    half: str = "float32",
) -> None:
    """Validate ``ds`` and write it as ``group`` under the zarr group ``root``."""
    from .progress import progress_bar
    from .schemas import schema_of, validate
    from .store import HALF_ENCODINGS, _check_text, _coordinates_attrs, _encode_half, _write_array

    schema = schema_of(ds, file=label, group=group)
    validate(ds, schema, file=label, group=group)
    if half not in HALF_ENCODINGS:
        raise ParameterError(
            f"{where(label, group)}: half={half!r}; expected one of {', '.join(HALF_ENCODINGS)}"
        )
    ds = _encode_half(ds, half, where(label, group))
    if isinstance(compression, str):
        compression = Compression.parse(compression)
    compression = compression or DEFAULT_COMPRESSION
    per_var_coords, group_coords = _coordinates_attrs(ds)
    source = ds.encoding.get("source") or ds.attrs.get("source_file") or "<in memory>"
    attrs = {}
    for key, value in ds.attrs.items():
        _check_text(value, f"{where(label, group)}: attribute {key!r}", source)
        attrs[str(key)] = _json_value(value)
    if group_coords:
        attrs["coordinates"] = group_coords
    g = root.create_group(group.strip("/"), attributes=attrs)
    total = sum(int(v.nbytes) for v in ds.variables.values())
    with progress_bar(total, f"write {group}", enabled=progress, unit="B") as bar:
        for name in [str(n) for n in ds.coords] + [str(n) for n in ds.data_vars]:
            var = ds.variables[name]
            is_string = np.dtype(var.dtype).kind in "USOT"
            vattrs = {str(k): _json_value(v) for k, v in var.attrs.items()}
            for key, value in var.attrs.items():
                _check_text(value, f"{where(label, group, name)}: attribute {key!r}", source)
            if name in per_var_coords:
                vattrs["coordinates"] = per_var_coords[name]
            cshape = _chunks(var, schema, chunks) if var.ndim else ()
            array = g.create_array(
                name,
                shape=var.shape,
                dtype=str if is_string else np.dtype(var.dtype),
                chunks=cshape or None,
                dimension_names=tuple(map(str, var.dims)),
                attributes=vattrs,
                fill_value="" if is_string else 0,
                config={"write_empty_chunks": True},
                **codecs_for(compression, np.dtype(object if is_string else var.dtype)),
            )
            data = var.data
            if is_string and isinstance(data, np.ndarray):
                data = data.astype(object)
                _check_text(data, where(label, group, name), source)
            if var.ndim == 0:
                array[...] = np.asarray(data, dtype=object if is_string else var.dtype)
            else:
                _write_array(array, _coarse(data, cshape), cshape, bar, (source, name))


# --------------------------------------------------------------------------- staging, local


_PID_TMP = r"\.(?P<pid>\d+)-[0-9a-f]{8}\.tmp$"


def _staging_name(name: str) -> str:
    return f".{name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp"


def recover_local(target: Path) -> list[Path]:
    """Clean what killed writers of ``target`` left: restore moved-away groups, drop staging.

    A staging directory of a writer that no longer runs holds at most the new
    groups (never published, deleted) and, under ``.replaced/``, groups moved
    out of the store just before a kill: those are put back where the store
    lacks them. Returns the staging directories removed.
    """
    from .store import _pid_alive

    parent = target.parent if str(target.parent) else Path(".")
    pattern = re.compile(rf"^\.{re.escape(target.name)}{_PID_TMP}")
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(parent):
            m = pattern.match(entry.name)
            if m is None or not entry.is_dir(follow_symlinks=False) or _pid_alive(int(m["pid"])):
                continue
            stage = Path(entry.path)
            moved = stage / ".replaced"
            if (moved / ZARR_JSON).is_file() and not target.exists():
                os.rename(moved, target)  # the whole old store, moved aside before a kill
            elif moved.is_dir():
                # shallowest first: a group goes back whole, with its arrays
                for doc in sorted(moved.rglob(ZARR_JSON), key=lambda p: len(p.parts)):
                    rel = doc.parent.relative_to(moved)
                    if doc.is_file() and rel.parts and not (target / rel).exists():
                        (target / rel).parent.mkdir(parents=True, exist_ok=True)
                        os.rename(doc.parent, target / rel)
            shutil.rmtree(stage, ignore_errors=True)
            removed.append(stage)
    return removed


def _atomic_store(path: Path) -> Any:
    """A zarr ``LocalStore`` that writes ``zarr.json`` documents by rename (never half)."""
    from zarr.storage import LocalStore

    class AtomicLocalStore(LocalStore):
        async def set(self, key: str, value: Any) -> None:
            if not key.endswith(ZARR_JSON):
                return await super().set(key, value)
            dest = Path(self.root) / key
            dest.parent.mkdir(parents=True, exist_ok=True)
            tmp = dest.with_name(f".{dest.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
            tmp.write_bytes(value.to_bytes())
            os.replace(tmp, dest)

    return AtomicLocalStore(path)


def _consolidate(store: Any) -> None:
    import zarr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "consolidated metadata is not in the v3 spec"
        zarr.consolidate_metadata(store, zarr_format=3)


def _publish_local(stage: Path, target: Path, groups: list[str], fresh: bool) -> None:
    from .store import _fsync_directory

    if fresh:
        _consolidate(_atomic_store(stage))
        old = None
        if target.exists():  # moved aside first: recover_local puts it back if killed now
            old = target.parent / _staging_name(target.name)
            old.mkdir()
            os.rename(target, old / ".replaced")
        os.rename(stage, target)
        _fsync_directory(target.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return
    for group in groups:
        rel = Path(group.strip("/"))
        for i in range(1, len(rel.parts)):  # parent groups the store lacks
            parent = Path(*rel.parts[:i])
            if not (target / parent / ZARR_JSON).is_file():
                (target / parent).mkdir(parents=True, exist_ok=True)
                shutil.copy2(stage / parent / ZARR_JSON, target / parent / ZARR_JSON)
        if (target / rel).exists():
            (stage / ".replaced" / rel).parent.mkdir(parents=True, exist_ok=True)
            os.rename(target / rel, stage / ".replaced" / rel)
        os.rename(stage / rel, target / rel)
        _fsync_directory((target / rel).parent)
    _consolidate(_atomic_store(target))
    shutil.rmtree(stage, ignore_errors=True)


# --------------------------------------------------------------------------- staging, remote


def _publish_remote(fs: Any, stage: str, target: str, groups: list[str], fresh: bool) -> None:
    stage, target = stage.rstrip("/"), target.rstrip("/")
    keys = sorted(k[len(stage) + 1 :] for k in fs.find(stage))
    if fresh:
        if fs.exists(target):
            fs.rm(target, recursive=True)
        chosen = keys
    else:
        chosen = []
        for group in groups:
            rel = group.strip("/")
            parts = rel.split("/")
            for i in range(1, len(parts)):
                doc = "/".join(parts[:i]) + "/" + ZARR_JSON
                if not fs.exists(f"{target}/{doc}"):
                    chosen.append(doc)
            if fs.exists(f"{target}/{rel}"):
                fs.rm(f"{target}/{rel}", recursive=True)
            chosen += [k for k in keys if k.startswith(rel + "/")]
    data = [k for k in chosen if not k.endswith(ZARR_JSON)]
    # metadata deepest first: every group's zarr.json after its arrays, the root's last
    docs = sorted((k for k in chosen if k.endswith(ZARR_JSON)), key=lambda k: -k.count("/"))
    for batch in (data, docs):
        if batch:
            fs.copy([f"{stage}/{k}" for k in batch], [f"{target}/{k}" for k in batch])
    fs.rm(stage, recursive=True)


# --------------------------------------------------------------------------- the one writer


def _root_attrs() -> dict[str, Any]:
    from .store import STORE_VERSION

    return {
        "cgstore_version": STORE_VERSION,
        "Conventions": "CF-1.10",
        "history": "written by cgstore",
    }


@contextlib.contextmanager
def _staging(target: Any, storage_options: Mapping[str, Any] | None) -> Iterator[tuple[Any, Any]]:
    """``(zarr store, location)`` of a staging area beside ``target``, removed on failure."""
    if is_url(target):
        from .storage import StoreURL, options_of, zarr_store

        fs, path = filesystem(target, storage_options)
        parent, _, name = path.rstrip("/").rpartition("/")
        stage = f"{parent}/{_staging_name(name)}"
        protocol = str(target).split("://", 1)[0]
        stage_url = StoreURL(f"{protocol}://{stage}", options_of(target, storage_options))
        store = zarr_store(stage_url, mode="w")
        try:
            yield store, (fs, stage)
        except BaseException:
            with contextlib.suppress(Exception):
                fs.rm(stage, recursive=True)
            raise
        return
    path = local_path(target)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise StoreError(f"{path}: cannot write, directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise StoreError(f"{path}: cannot write, directory {parent} is not writable")
    recover_local(path)
    stage = parent / _staging_name(path.name)
    stage.mkdir()
    try:
        yield _atomic_store(stage), stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def _existing(target: Any, storage_options: Mapping[str, Any] | None) -> str:
    """``"none"``, ``"cgstore"`` (a cgstore Zarr store) or ``"foreign"`` (anything else)."""
    from .zarr_read import check_root, read_json

    if not is_url(target):
        path = local_path(target)
        if not path.exists():
            return "none"
        if not path.is_dir():
            return "foreign"
        if not any(path.iterdir()):
            return "none"
    try:
        doc = read_json(target, ZARR_JSON, storage_options)
    except StoreError:
        raise
    if doc is None:
        if is_url(target):
            fs, root = filesystem(target, storage_options)
            try:
                return "foreign" if fs.exists(root) and fs.find(root) else "none"
            except Exception as exc:  # noqa: BLE001
                raise remote_error(target, exc, "cannot be reached") from None
        return "foreign"
    if "cgstore_version" not in (doc.get("attributes") or {}):
        return "foreign"  # a Zarr store, not ours
    check_root(target, storage_options)  # a newer or broken store is never written into
    return "cgstore"


def write_datasets(
    target: Any,
    datasets: Mapping[str, Any] | Iterable[tuple[str, Any]],
    *,
    if_exists: str = "fail",
    chunks: Mapping[str, int] | None = None,
    compression: Compression | str | None = None,
    progress: bool = False,
    half: str = "float32",
    storage_options: Mapping[str, Any] | None = None,
) -> list[str]:
    """Write ``{group: dataset}`` into a new or existing Zarr v3 store, published atomically.

    The same contract as :func:`cgstore.formats.store.write_datasets`
    (``if_exists`` ``"fail"``, ``"replace_group"``, ``"replace_file"``), on a
    local directory or an fsspec URL (``s3://bucket/db.zarr``).

    Examples
    --------
    >>> import tempfile, os
    >>> from cgstore.formats import samples
    >>> path = os.path.join(tempfile.mkdtemp(), "s.zarr")
    >>> write_datasets(path, {"gaze/walk": samples.sample_gaze()})
    ['/gaze/walk']
    >>> import xarray as xr
    >>> xr.open_zarr(path, group="gaze/walk").attrs["cgstore_kind"]
    'gaze'
    """
    import zarr

    from .store import IF_EXISTS

    if if_exists not in IF_EXISTS:
        raise ParameterError(
            f"{target}: if_exists={if_exists!r}; expected one of {', '.join(IF_EXISTS)}"
        )
    state = _existing(target, storage_options)
    if state == "foreign" and if_exists == "fail":
        raise StoreError(
            f"{target}: already exists and is not a cgstore store; pass --force to replace it"
        )
    fresh = state != "cgstore" or if_exists == "replace_file"
    items = datasets.items() if isinstance(datasets, Mapping) else datasets
    label = str(target)
    written: list[str] = []
    with _staging(target, storage_options) as (store, location):
        if fresh:
            attrs = _root_attrs()
        else:
            from .zarr_read import read_json

            attrs = read_json(target, ZARR_JSON, storage_options).get("attributes", {})
        root = zarr.open_group(store, mode="w", zarr_format=3, attributes=attrs)
        for group, ds in items:
            group = "/" + group.strip("/")
            if not fresh and if_exists == "fail" and _has_group(target, group, storage_options):
                raise StoreError(
                    f"{where(target, group)}: the store already holds this group; pass --force "
                    "to replace it"
                )
            write_group(
                root,
                group,
                ds,
                label=label,
                chunks=chunks,
                compression=compression,
                progress=progress,
                half=half,
            )
            written.append(group)
        if is_url(target):
            fs, stage = location
            if fresh:
                _consolidate(store)
            _publish_remote(fs, stage, filesystem(target, storage_options)[1], written, fresh)
            if not fresh:
                _consolidate(_target_store(target, storage_options))
        else:
            _publish_local(location, local_path(target), written, fresh)
    return written


def _target_store(target: Any, storage_options: Mapping[str, Any] | None) -> Any:
    from .storage import zarr_store

    return zarr_store(target, mode="w", storage_options=storage_options)


def _has_group(target: Any, group: str, storage_options: Mapping[str, Any] | None) -> bool:
    from .zarr_read import read_json

    return read_json(target, f"{group.strip('/')}/{ZARR_JSON}", storage_options) is not None

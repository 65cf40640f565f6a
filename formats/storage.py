"""Where a store lives: a local path, an fsspec URL or a file-like object; HDF5 or Zarr v3.

Every reader that opens a store by *name* goes through this module, so the
same block functions run on a local HDF5 file, a local Zarr directory, a Zarr
store on an object store (``s3://bucket/x.zarr``) or an HDF5 file served over
HTTP, in-process or on Dask workers that share no file system.

A URL's fsspec options (endpoint, credentials) travel with it as a
:class:`StoreURL`: a ``str`` that carries ``storage_options`` and keeps them
when pickled, so a :class:`~cgstore.btfstore.factorize.matrix.BTFMatrix` whose
``path`` is one reopens the store on a worker by itself (never an open handle).

Examples
--------
>>> url = with_options("s3://bucket/a.zarr", anon=True)
>>> isinstance(url, str), url.storage_options
(True, {'anon': True})
>>> store_format("s3://bucket/a.zarr")
'zarr'
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import StoreError, where

#: Name of the metadata document of every Zarr v3 node.
ZARR_JSON = "zarr.json"
#: Connection bounds for object stores when the caller sets none (seconds, attempts).
DEFAULT_S3_CONFIG = {"connect_timeout": 5, "read_timeout": 60, "retries": {"max_attempts": 2}}


class StoreURL(str):
    """A store URL that carries its fsspec ``storage_options`` (and pickles with them)."""

    storage_options: dict[str, Any]

    def __new__(cls, url: str, storage_options: Mapping[str, Any] | None = None) -> StoreURL:
        obj = super().__new__(cls, url)
        obj.storage_options = dict(storage_options or {})
        return obj

    def __reduce__(self) -> tuple[Any, ...]:
        return (StoreURL, (str(self), self.storage_options))

    def __repr__(self) -> str:
        return f"StoreURL({str(self)!r})"  # never print credentials


def with_options(url: str, **storage_options: Any) -> StoreURL:
    """``url`` with fsspec ``storage_options`` attached (see :class:`StoreURL`)."""
    return StoreURL(url, storage_options)


def is_url(target: Any) -> bool:
    """Whether ``target`` is an fsspec URL (``s3://``, ``http://``, ``reference://``, ...)."""
    return isinstance(target, str) and "://" in target and not target.startswith("file://")


def options_of(target: Any, given: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """fsspec options for ``target``: those it carries, updated by ``given``."""
    return {**getattr(target, "storage_options", {}), **(given or {})}


def local_path(target: Any) -> Path:
    """The local path of a non-URL ``target`` (``file://`` stripped)."""
    return Path(os.fspath(target).removeprefix("file://"))


def filesystem(url: str, storage_options: Mapping[str, Any] | None = None) -> tuple[Any, str]:
    """``(fsspec filesystem, path inside it)`` for ``url``, with bounded S3 timeouts."""
    try:
        import fsspec
    except ImportError:
        raise StoreError(
            f"{url}: opening URLs needs fsspec (pip install 'cgstore[remote]')"
        ) from None
    protocol = str(url).split("://", 1)[0]
    try:
        return fsspec.core.url_to_fs(str(url), **fsspec_options(url, storage_options))
    except ImportError as exc:
        raise StoreError(
            f"{url}: the {protocol!r} protocol needs a package that is not installed ({exc}); "
            "pip install 'cgstore[remote]'"
        ) from None
    except (OSError, ValueError, TypeError) as exc:
        raise StoreError(f"{url}: cannot be opened ({one_line(exc)})") from None


def fsspec_options(url: str, storage_options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The options ``url`` carries, updated by ``storage_options``, with bounded S3 timeouts."""
    options = options_of(url, storage_options)
    if str(url).split("://", 1)[0] in ("s3", "s3a"):
        config = {**DEFAULT_S3_CONFIG, **options.get("config_kwargs", {})}
        options = {**options, "config_kwargs": config}
    return options


def one_line(exc: BaseException) -> str:
    """The first line of ``exc``'s message (its type when it has none)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def remote_error(label: object, exc: BaseException, what: str = "cannot be read") -> StoreError:
    """A one-line :class:`StoreError` for a failed request (refused, denied, timed out)."""
    text = one_line(exc)
    low = text.lower() + " " + type(exc).__name__.lower()
    if any(
        s in low for s in ("accessdenied", "access denied", "forbidden", "403", "invalidaccess")
    ):
        reason = f"access denied: the credentials were refused ({text})"
    elif any(s in low for s in ("signaturedoesnotmatch", "expiredtoken", "invalidtoken")):
        reason = f"access denied: the credentials were refused ({text})"
    elif any(s in low for s in ("connect", "refused", "timeout", "timed out", "unreachable")):
        reason = f"unreachable ({text})"
    else:
        reason = text
    return StoreError(f"{label}: {what}: {reason}")


# --------------------------------------------------------------------------- which format


def _exists(url: str, key: str, options: Mapping[str, Any] | None) -> bool:
    fs, root = filesystem(url, options)
    try:
        return bool(fs.exists(f"{root.rstrip('/')}/{key}"))
    except FileNotFoundError:
        return False
    except Exception as exc:  # noqa: BLE001 - every transport failure becomes one line
        raise remote_error(url, exc, "cannot be reached") from None


def store_format(target: Any, storage_options: Mapping[str, Any] | None = None) -> str:
    """``"zarr"`` or ``"hdf5"``: what ``target`` holds (or, if it does not exist, will hold).

    A Zarr store is a directory (or URL prefix) with a root ``zarr.json``, or a
    name ending in ``.zarr``; kerchunk references (``reference://``) open as
    Zarr; everything else (files, URLs of files, file-like objects) as HDF5.
    """
    if not isinstance(target, str | os.PathLike):
        return "hdf5"
    text = os.fspath(target)
    if text.startswith("reference://"):
        return "zarr"
    if text.rstrip("/").lower().endswith(".zarr"):
        return "zarr"
    if is_url(text):
        if text.startswith(("http://", "https://")):
            return "hdf5"  # a file over HTTP; a .zarr URL is caught above
        return (
            "zarr"
            if _exists(StoreURL(text, options_of(target)), ZARR_JSON, storage_options)
            else "hdf5"
        )
    path = local_path(text)
    return "zarr" if (path / ZARR_JSON).is_file() else "hdf5"


def list_non_hdf5_datasets(target: Any) -> list[Any] | None:
    """The datasets of a Zarr store or a kerchunk reference file; ``None`` for HDF5."""
    from .references import is_reference_file

    if is_reference_file(target):
        from .references import list_datasets

        return list_datasets(target)
    if is_zarr(target):
        from .zarr_read import list_datasets

        return list_datasets(target)
    return None


def is_zarr(target: Any, storage_options: Mapping[str, Any] | None = None) -> bool:
    """Whether ``target`` is (or names) a Zarr store (see :func:`store_format`)."""
    return store_format(target, storage_options) == "zarr"


# --------------------------------------------------------------------------- opening


def zarr_store(
    target: Any, *, mode: str = "r", storage_options: Mapping[str, Any] | None = None
) -> Any:
    """A zarr ``Store`` on ``target`` (local directory or fsspec URL).

    Read-only stores refuse missing chunks (see :class:`~.zarr_read.StrictStore`).
    """
    from zarr.storage import FsspecStore, LocalStore

    read_only = mode == "r"
    if is_url(target):
        # zarr runs its own event loop: an asynchronous filesystem of its own
        options = {**fsspec_options(target, storage_options), "asynchronous": True}
        try:
            base = FsspecStore.from_url(str(target), storage_options=options, read_only=read_only)
        except Exception as exc:  # noqa: BLE001 - every transport failure becomes one line
            raise remote_error(target, exc, "cannot be opened") from None
    else:
        base = LocalStore(local_path(target), read_only=read_only)
    if not read_only:
        return base
    from .zarr_read import StrictStore

    return StrictStore(base, label=str(target))


@contextlib.contextmanager
def open_store(target: Any, storage_options: Mapping[str, Any] | None = None) -> Iterator[Any]:
    """The root of a store, read-only: an :class:`h5py.File` or a :class:`zarr.Group`.

    Both index groups and arrays by path (``root["btf/x"]["reflectance"][0:4]``)
    and have ``attrs``, ``shape``, ``dtype`` and ``chunks``: the common ground of
    the block readers. ``target`` is a path, a URL (HDF5 or Zarr) or a file-like
    object (HDF5).
    """
    if is_zarr(target, storage_options):
        from .zarr_read import open_root

        yield open_root(target, storage_options)
        return
    source, label = hdf5_source(target, storage_options)
    with open_hdf5(source, label) as f:
        yield f


def hdf5_source(target: Any, storage_options: Mapping[str, Any] | None = None) -> tuple[Any, str]:
    """What h5py/h5netcdf open (a path or a file-like object) and its name for messages.

    Paths open as files; fsspec URLs (``http://``, ``s3://``, ...) open as
    fsspec file objects, read lazily by byte ranges; file-like objects (with
    ``read`` and ``seek``, e.g. :class:`io.BytesIO`) are read as they are.
    """
    if is_url(target):
        fs, path = filesystem(target, storage_options)
        try:
            return fs.open(path, mode="rb"), str(target)
        except Exception as exc:  # noqa: BLE001 - every transport failure becomes one line
            raise remote_error(target, exc, "cannot be opened") from None
    if isinstance(target, str | os.PathLike):
        path = local_path(target)
        return path, str(path)
    if hasattr(target, "read") and hasattr(target, "seek"):
        return target, str(getattr(target, "name", type(target).__name__))
    raise StoreError(
        f"a store is a path, an fsspec URL or a file-like object; got {type(target).__name__}"
    )


@contextlib.contextmanager
def open_hdf5(source: Any, label: str) -> Iterator[Any]:
    """``source`` (see :func:`hdf5_source`) open in h5py, failures as :class:`StoreError`."""
    from .store import open_h5

    if isinstance(source, Path):
        with open_h5(source) as f:
            yield f
        return
    import h5py

    try:
        f = h5py.File(source, "r")
    except OSError as exc:
        raise StoreError(f"{label}: cannot be opened as HDF5 ({one_line(exc)})") from None
    with f:
        yield f


@dataclass(frozen=True)
class StoreStamp:
    """What changes when a store is rewritten: modification time [ns] and size [bytes]."""

    st_mtime_ns: int
    st_size: int


def stat_store(target: Any) -> StoreStamp:
    """A :class:`StoreStamp` of ``target`` (an HDF5 file, or the root ``zarr.json`` that
    every Zarr write rewrites), e.g. to key caches of blocks read from it."""
    if is_url(target):
        fs, root = filesystem(target)
        key = f"{root.rstrip('/')}/{ZARR_JSON}" if is_zarr(target) else root
        try:
            info = fs.info(key)
        except Exception as exc:  # noqa: BLE001
            raise remote_error(target, exc, "cannot be reached") from None
        tag = info.get("ETag") or info.get("LastModified") or info.get("mtime") or ""
        return StoreStamp(hash(str(tag)), int(info.get("size") or 0))
    path = local_path(target)
    st = os.stat(path / ZARR_JSON if (path / ZARR_JSON).is_file() else path)
    return StoreStamp(st.st_mtime_ns, st.st_size)


def dim_names(array: Any) -> list[str]:
    """Dimension names of an h5py dataset (its scales) or a zarr v3 array (``dimension_names``)."""
    metadata = getattr(array, "metadata", None)
    if metadata is not None and hasattr(metadata, "dimension_names"):
        names = metadata.dimension_names or ()
        return [str(n) if n is not None else f"dim_{i}" for i, n in enumerate(names)] or [
            f"dim_{i}" for i in range(array.ndim)
        ]
    from .blocks import _dim_names

    return _dim_names(array)


@contextlib.contextmanager
def open_variable(target: Any, group: str, variable: str) -> Iterator[tuple[Any, list[str]]]:
    """``(array, dims)`` of ``group/variable`` of the store ``target``, open for reading."""
    group = "/" + group.strip("/")
    with open_store(target) as root:
        try:
            array = root[group.strip("/")][variable] if group != "/" else root[variable]
        except KeyError:
            raise StoreError(f"{where(target, group, variable)}: no such variable") from None
        yield array, dim_names(array)

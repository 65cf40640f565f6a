"""Virtual Zarr references to a cgstore HDF5 store: open it lazily where it is, never copied.

:func:`make_references` runs kerchunk's ``SingleHdf5ToZarr`` over a store and
writes a reference file (JSON): for every chunk of every variable, the URL of
the HDF5 file, its byte offset and length (small chunks such as text
coordinates inlined). ``xarray.open_dataset("refs.json", group=...,
engine="cgstore")`` then reads the store chunk by chunk with HTTP range
requests (or from an object store), validated and decoded like the file
itself. kerchunk writes Zarr v2 metadata; dimension names are its
``_ARRAY_DIMENSIONS``, which we cut to the names the store declares, and the
metadata is consolidated (``.zmetadata``) so opening needs no listing.

Examples
--------
>>> import json, os, tempfile
>>> from cgstore.formats import samples, store
>>> d = tempfile.mkdtemp()
>>> h5 = os.path.join(d, "s.h5")
>>> _ = store.write_datasets(h5, {"gaze/walk": samples.sample_gaze()})
>>> refs = make_references(h5, os.path.join(d, "refs.json"))
>>> is_reference_file(os.path.join(d, "refs.json"))
True
>>> import xarray as xr
>>> xr.open_dataset(os.path.join(d, "refs.json"), engine="cgstore").attrs["cgstore_kind"]
'gaze'
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from .errors import FormatError, StoreError, where
from .storage import is_url, one_line, remote_error

if TYPE_CHECKING:
    import xarray as xr

#: Chunks up to this many bytes are stored inside the reference file.
INLINE_BYTES = 300


def make_references(
    store_path: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    url: str | None = None,
    storage_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """kerchunk references to every dataset of the HDF5 store ``store_path``.

    Parameters
    ----------
    store_path
        The HDF5 store (a local path or a URL kerchunk can read).
    out
        Write the references there as JSON (atomically); ``None``: only return them.
    url
        Where readers will find the file (e.g. ``http://host/db.h5``); default
        ``store_path`` itself.
    storage_options
        fsspec options to read ``store_path`` when it is a URL.

    Returns
    -------
    dict
        ``{"version": 1, "refs": {...}}``.
    """
    from kerchunk.hdf import SingleHdf5ToZarr

    from .store import list_datasets

    if not is_url(store_path):
        list_datasets(store_path)  # a clear error for a missing, damaged or foreign file
    import fsspec

    source = os.fspath(store_path)
    try:
        # an open file: kerchunk then records ``url`` (given a name, it records the name)
        with fsspec.open(source, "rb", **dict(storage_options or {})) as fh:
            refs = SingleHdf5ToZarr(
                fh, url=url or source, inline_threshold=INLINE_BYTES
            ).translate()
    except Exception as exc:  # noqa: BLE001 - kerchunk and h5py raise several types
        raise FormatError(f"{store_path}: cannot be referenced ({one_line(exc)})") from None
    refs = _tidy(refs)
    if out is not None:
        from .store import atomic_file

        with atomic_file(out, overwrite=True) as tmp:
            tmp.write_text(json.dumps(refs))
    return refs


def _doc(value: Any) -> dict[str, Any]:
    return json.loads(value) if isinstance(value, str | bytes) else dict(value)


def _tidy(refs: dict[str, Any]) -> dict[str, Any]:
    """Dimension names without their group path, and consolidated ``.zmetadata``."""
    table = dict(refs["refs"])
    for key, value in list(table.items()):
        if key.endswith(".zattrs"):
            attrs = _doc(value)
            dims = attrs.get("_ARRAY_DIMENSIONS")
            if dims:
                attrs["_ARRAY_DIMENSIONS"] = [str(d).rsplit("/", 1)[-1] for d in dims]
                table[key] = json.dumps(attrs)
    metadata = {
        k: _doc(v)
        for k, v in table.items()
        if k.rsplit("/", 1)[-1] in (".zarray", ".zattrs", ".zgroup")
    }
    table[".zmetadata"] = json.dumps({"zarr_consolidated_format": 1, "metadata": metadata})
    return {"version": refs.get("version", 1), "refs": table}


def is_reference_file(target: Any) -> bool:
    """Whether ``target`` is a local kerchunk reference file (``.json`` with ``refs``)."""
    if not isinstance(target, str | os.PathLike) or is_url(target):
        return False
    path = os.fspath(target)
    if not path.lower().endswith(".json") or not os.path.isfile(path):
        return False
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return b'"refs"' in head or b'"version"' in head


def _load(target: Any) -> dict[str, Any]:
    try:
        with open(os.fspath(target), "rb") as fh:
            refs = json.load(fh)
    except (OSError, ValueError) as exc:
        raise FormatError(f"{target}: not a readable reference file ({one_line(exc)})") from None
    if not isinstance(refs, dict) or "refs" not in refs:
        raise FormatError(f"{target}: not a kerchunk reference file (no 'refs')")
    return refs


def list_datasets(target: Any) -> list[Any]:
    """The cgstore dataset groups a reference file points to."""
    from .schemas import KIND_ATTR, VERSION_ATTR
    from .store import DatasetInfo

    table = _load(target)["refs"]
    found = []
    for key in sorted(table):
        if key.endswith("/.zattrs") and f"{key[: -len('.zattrs')]}.zgroup" in table:
            attrs = _doc(table[key])
            if KIND_ATTR in attrs:
                version = attrs.get(VERSION_ATTR, 0)
                found.append(
                    DatasetInfo(
                        "/" + key[: -len("/.zattrs")],
                        str(attrs[KIND_ATTR]),
                        version if isinstance(version, int) else 0,
                    )
                )
    return found


def root_attrs(target: Any) -> dict[str, Any]:
    """The root attributes of the referenced store (without netCDF's reserved ones)."""
    table = _load(target)["refs"]
    attrs = _doc(table[".zattrs"]) if ".zattrs" in table else {}
    return {k: v for k, v in attrs.items() if not k.startswith("_")}


def open_dataset(
    target: Any,
    group: str,
    *,
    storage_options: Mapping[str, Any] | None = None,
    drop_variables: Any = None,
    chunks: Any = None,
) -> xr.Dataset:
    """``group`` of the referenced store as a lazy Dataset (chunks fetched when read)."""
    import fsspec
    from zarr.storage import FsspecStore

    from .zarr_read import StrictStore, open_xarray

    refs = _load(target)
    table = refs["refs"]
    group = "/" + group.strip("/")
    if f"{group.strip('/')}/.zgroup" not in table:
        raise StoreError(f"{where(target, group)}: no such group in the references")
    remote = next(
        (v[0] for v in table.values() if isinstance(v, list) and v and isinstance(v[0], str)), ""
    )
    protocol = remote.split("://", 1)[0] if "://" in remote else "file"
    try:
        fs = fsspec.filesystem(
            "reference",
            fo=refs,
            remote_protocol=protocol,
            remote_options={
                **({"asynchronous": True} if protocol != "file" else {}),
                **dict(storage_options or {}),
            },
            asynchronous=True,
        )
    except Exception as exc:  # noqa: BLE001
        raise remote_error(target, exc, "cannot be opened") from None
    store = StrictStore(FsspecStore(fs, read_only=True, path=""), label=str(target))
    return open_xarray(
        store,
        target,
        group,
        zarr_format=2,
        consolidated=True,
        drop_variables=drop_variables,
        mask_and_scale=False,
        chunks=chunks,
    )

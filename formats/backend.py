"""The ``engine="cgstore"`` xarray backend.

``xarray.open_dataset(path, group=..., engine="cgstore")`` opens one dataset
lazily (pass ``chunks={}`` for dask arrays aligned with the HDF5 chunks, which
the underlying h5netcdf store reports as ``preferred_chunks``), validates it
against the schema of its kind and applies the kind's decoder.
``xarray.open_datatree(path, engine="cgstore")`` opens every dataset of a store
as one tree (without the netCDF library's reserved root attributes such as
``_NCProperties``, so ``tree.to_netcdf(out)`` writes it back).

``path`` may be a file path, an fsspec URL (``http://...``, ``s3://...``;
needs ``fsspec`` and, for HTTP, ``aiohttp``) or a file-like object
(``io.BytesIO``, an open binary file): h5netcdf reads all of them lazily.
float16 stored as uint16 bits (``half="bits"`` of the store writer) is
decoded back to float16.
"""

from __future__ import annotations

import contextlib
import importlib
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from xarray.backends import BackendEntrypoint

from .errors import StoreError
from .references import is_reference_file
from .storage import is_zarr

if TYPE_CHECKING:
    import xarray as xr

#: Decoders applied on open, by kind: ``"module:function"`` taking and returning a Dataset.
DECODERS: dict[str, str] = {"btf_factors": "cgstore.formats.btf_decode:decode_dataset"}


#: Root attributes that netCDF/HDF5 libraries reserve (xarray refuses to write them back).
RESERVED_ATTRS = frozenset(
    {"_NCProperties", "_Netcdf4Dimid", "_Netcdf4Coordinates", "_nc3_strict", "_SuperblockVersion"}
    | {"_IsNetcdf4", "DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME"}
)


def _is_url(obj: Any) -> bool:
    from .storage import is_url

    return is_url(obj)


def _source(filename_or_obj: Any, storage_options: dict[str, Any] | None = None) -> tuple[Any, str]:
    """What h5py/h5netcdf open and its name (see :func:`cgstore.formats.storage.hdf5_source`)."""
    from .storage import hdf5_source

    return hdf5_source(filename_or_obj, storage_options)


def _h5(source: Any, label: str) -> contextlib.AbstractContextManager[Any]:
    """``source`` (see :func:`_source`) open in h5py, failures as :class:`StoreError`."""
    from .storage import open_hdf5

    return open_hdf5(source, label)


def _float16_of_bits(bits: Any) -> np.ndarray:
    """float16 values of their uint16 bits (the same memory, reinterpreted)."""
    return np.asarray(bits).view(np.float16)


def decode_half(ds: Any) -> xr.Dataset:
    """``ds`` with its float16-bits variables (uint16, ``cgstore_dtype``) as float16, lazily."""
    import xarray as xr

    try:
        from xarray.coding.common import lazy_elemwise_func
    except ImportError:  # xarray < 2025
        from xarray.coding.variables import lazy_elemwise_func

    from .store import HALF_ATTR, is_half_bits

    for name in [n for n, v in ds.variables.items() if is_half_bits(v.dtype, v.attrs)]:
        var = ds.variables[name]
        attrs = {k: v for k, v in var.attrs.items() if k != HALF_ATTR}
        data = lazy_elemwise_func(var._data, _float16_of_bits, np.float16)
        encoding = {k: v for k, v in var.encoding.items() if k != "dtype"}
        ds[name] = xr.Variable(var.dims, data, attrs, encoding)
    return ds


def open_group(
    path: Any,
    group: str,
    *,
    drop_variables: str | Iterable[str] | None = None,
    validate: bool = True,
    decode: bool = True,
    allow_external: bool = False,
    label: str | None = None,
) -> xr.Dataset:
    """Open ``group`` of ``path`` (a path or file-like object) lazily, validated and decoded.

    Data outside the file (external links, external storage, virtual datasets)
    is refused unless ``allow_external`` (see :mod:`cgstore.formats.h5_safety`).
    """
    import xarray as xr

    from .h5_safety import check_self_contained

    label = label or str(path)
    kind = None
    with _h5(path, label) as f:
        check_self_contained(f, group or "/", allow_external=allow_external, label=label)
        if decode:
            kind = f[group].attrs.get("cgstore_kind")
            kind = kind.decode() if isinstance(kind, bytes) else kind
    try:
        ds = xr.open_dataset(
            path,
            group=group,
            engine="h5netcdf",
            drop_variables=drop_variables,
            decode_times=False,
            decode_timedelta=False,
            # a decoder builds dask graphs on the stored chunks (never one giant block)
            **({"chunks": {}} if kind in DECODERS else {}),
        )
    except OSError as exc:
        raise StoreError(f"{label}:{group}: cannot be read ({exc})") from None
    return finish_open(ds, label, group, validate=validate, decode=decode)


def finish_open(ds: Any, label: str, group: str, *, validate: bool, decode: bool) -> xr.Dataset:
    """The part of opening shared by HDF5 and Zarr: float16 bits, schema check, decoder."""
    from .schemas import schema_of
    from .schemas import validate as validate_schema

    ds = decode_half(ds)
    if validate:
        schema = schema_of(ds, file=label, group=group)
        try:
            validate_schema(ds, schema, file=label, group=group)
        except Exception:
            ds.close()
            raise
    kind = str(ds.attrs.get("cgstore_kind"))
    if decode and kind in DECODERS:
        module, _, func = DECODERS[kind].partition(":")
        ds = _keep_dask_chunks(getattr(importlib.import_module(module), func)(ds))
    return ds


def _keep_dask_chunks(ds: Any) -> xr.Dataset:
    """Record the decoded block shape as ``preferred_chunks`` of every variable.

    ``chunks={}`` then keeps the decoder's blocks (which follow the stored
    chunks) instead of merging each variable into one chunk, and coordinates
    get the same chunks along each dimension as the data.
    """
    preferred: dict[str, int] = {}
    for var in ds.data_vars.values():
        chunks = getattr(var.data, "chunks", None)
        if chunks is not None and hasattr(var.data, "dask"):
            for dim, c in zip(var.dims, chunks, strict=True):
                if c:
                    preferred.setdefault(str(dim), int(c[0]))
    for var in ds.variables.values():
        var.encoding["preferred_chunks"] = {
            str(d): preferred[str(d)] for d in var.dims if str(d) in preferred
        }
    return ds


class CgstoreBackendEntrypoint(BackendEntrypoint):
    """xarray backend for cgstore files (netCDF-4/HDF5 with schema-checked groups)."""

    description = "Open cgstore stores: validated BTF, particle, gaze and descriptor datasets"
    url = "https://github.com/cgstore/cgstore"
    open_dataset_parameters = (
        "filename_or_obj",
        "drop_variables",
        "group",
        "validate",
        "decode",
        "allow_external",
        "storage_options",
    )
    supports_groups = True

    def guess_can_open(self, filename_or_obj: Any) -> bool:
        """True for HDF5 files (by magic bytes) whose root carries ``cgstore_version``."""
        if not isinstance(filename_or_obj, str | os.PathLike) or _is_url(filename_or_obj):
            return False
        from .store import is_hdf5

        path = Path(filename_or_obj)
        if (path / "zarr.json").is_file():
            from .zarr_read import check_root

            try:
                check_root(path)
            except Exception:  # noqa: BLE001 - not ours, then
                return False
            return True
        if not path.is_file() or not is_hdf5(path):
            return False
        import h5py

        try:
            with h5py.File(path, "r") as f:
                return "cgstore_version" in f.attrs
        except OSError:
            return False

    def open_dataset(  # type: ignore[override]
        self,
        filename_or_obj: Any,
        *,
        drop_variables: str | Iterable[str] | None = None,
        group: str | None = None,
        validate: bool = True,
        decode: bool = True,
        allow_external: bool = False,
        storage_options: dict[str, Any] | None = None,
    ) -> xr.Dataset:
        from .store import resolve_group

        if is_reference_file(filename_or_obj):
            return open_reference_group(
                filename_or_obj,
                group,
                drop_variables=drop_variables,
                validate=validate,
                decode=decode,
                storage_options=storage_options,
            )
        if is_zarr(filename_or_obj, storage_options):
            return open_zarr_group(
                filename_or_obj,
                group,
                drop_variables=drop_variables,
                validate=validate,
                decode=decode,
                storage_options=storage_options,
            )
        source, label = _source(filename_or_obj, storage_options)
        with _h5(source, label) as f:
            group = resolve_group(f if not isinstance(source, Path) else source, group)
        return open_group(
            source,
            group,
            drop_variables=drop_variables,
            validate=validate,
            decode=decode,
            allow_external=allow_external,
            label=label,
        )

    def open_groups_as_dict(  # type: ignore[override]
        self,
        filename_or_obj: Any,
        *,
        drop_variables: str | Iterable[str] | None = None,
        validate: bool = True,
        decode: bool = True,
        allow_external: bool = False,
        storage_options: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        import xarray as xr

        from .store import list_datasets

        if is_reference_file(filename_or_obj):
            from .references import list_datasets as list_refs
            from .references import root_attrs

            tree: dict[str, Any] = {"/": xr.Dataset(attrs=root_attrs(filename_or_obj))}
            for info in list_refs(filename_or_obj):
                tree[info.group] = open_reference_group(
                    filename_or_obj,
                    info.group,
                    drop_variables=drop_variables,
                    validate=validate,
                    decode=decode,
                    storage_options=storage_options,
                )
            return tree
        if is_zarr(filename_or_obj, storage_options):
            return zarr_groups_as_dict(
                filename_or_obj,
                drop_variables=drop_variables,
                validate=validate,
                decode=decode,
                storage_options=storage_options,
            )
        source, label = _source(filename_or_obj, storage_options)
        with _h5(source, label) as f:
            root_attrs = {
                k: (v.decode() if isinstance(v, bytes) else v)
                for k, v in f.attrs.items()
                if k not in RESERVED_ATTRS
            }
            infos = list_datasets(f)
        groups: dict[str, Any] = {"/": xr.Dataset(attrs=root_attrs)}
        for info in infos:
            groups[info.group] = open_group(
                source,
                info.group,
                drop_variables=drop_variables,
                validate=validate,
                decode=decode,
                allow_external=allow_external,
                label=label,
            )
        return groups

    def open_datatree(  # type: ignore[override]
        self, filename_or_obj: Any, **kwargs: Any
    ) -> xr.DataTree:
        from xarray import DataTree

        return DataTree.from_dict(self.open_groups_as_dict(filename_or_obj, **kwargs))


def open_zarr_group(
    target: Any,
    group: str | None,
    *,
    drop_variables: str | Iterable[str] | None = None,
    validate: bool = True,
    decode: bool = True,
    storage_options: dict[str, Any] | None = None,
) -> xr.Dataset:
    """``group`` of a cgstore Zarr store (path or URL), validated and decoded like HDF5."""
    from . import zarr_read
    from .storage import StoreURL, is_url, options_of

    options = options_of(target, storage_options)
    if is_url(target):
        target = StoreURL(str(target), options)
    from .store import resolve_group

    group = resolve_group(target, group)
    kind = next(i.kind for i in zarr_read.list_datasets(target, options) if i.group == group)
    ds = zarr_read.open_dataset(
        target,
        group,
        storage_options=options,
        drop_variables=drop_variables,
        chunks={} if decode and kind in DECODERS else None,
    )
    return finish_open(ds, str(target), group, validate=validate, decode=decode)


def zarr_groups_as_dict(target: Any, **kwargs: Any) -> dict[str, Any]:
    """Every dataset of a cgstore Zarr store, keyed by group (``"/"``: root attributes)."""
    import xarray as xr

    from . import zarr_read
    from .storage import options_of

    options = options_of(target, kwargs.pop("storage_options", None))
    root = zarr_read.check_root(target, options)
    groups: dict[str, Any] = {"/": xr.Dataset(attrs=dict(root))}
    for info in zarr_read.list_datasets(target, options):
        groups[info.group] = open_zarr_group(target, info.group, storage_options=options, **kwargs)
    return groups


def open_reference_group(
    refs: Any,
    group: str | None,
    *,
    drop_variables: str | Iterable[str] | None = None,
    validate: bool = True,
    decode: bool = True,
    storage_options: dict[str, Any] | None = None,
) -> xr.Dataset:
    """``group`` of the HDF5 store a kerchunk reference file points to, lazily, validated."""
    from . import references
    from .store import resolve_group

    group = resolve_group(refs, group)
    kind = next(i.kind for i in references.list_datasets(refs) if i.group == group)
    ds = references.open_dataset(
        refs,
        group,
        storage_options=storage_options,
        drop_variables=drop_variables,
        chunks={} if decode and kind in DECODERS else None,
    )
    return finish_open(ds, str(refs), group, validate=validate, decode=decode)

"""The ``engine="cgstore"`` xarray backend.

``xarray.open_dataset(path, group=..., engine="cgstore")`` opens one dataset
lazily (pass ``chunks={}`` for dask arrays aligned with the HDF5 chunks, which
the underlying h5netcdf store reports as ``preferred_chunks``), validates it
against the schema of its kind and applies the kind's decoder.
``xarray.open_datatree(path, engine="cgstore")`` opens every dataset of a store
as one tree.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from xarray.backends import BackendEntrypoint

from .errors import StoreError

#: Decoders applied on open, by kind: ``"module:function"`` taking and returning a Dataset.
DECODERS: dict[str, str] = {"btf_factors": "cgstore.formats.btf_decode:decode_dataset"}


def _path_of(filename_or_obj: Any) -> Path:
    if isinstance(filename_or_obj, str | os.PathLike):
        return Path(filename_or_obj)
    raise StoreError(
        f"engine='cgstore' opens files by path (workers reopen them by path); got "
        f"{type(filename_or_obj).__name__}"
    )


def open_group(
    path: Path,
    group: str,
    *,
    drop_variables: str | Iterable[str] | None = None,
    validate: bool = True,
    decode: bool = True,
    allow_external: bool = False,
) -> Any:
    """Open ``group`` of ``path`` lazily, validated and decoded (see module docs).

    Data outside the file (external links, external storage, virtual datasets)
    is refused unless ``allow_external`` (see :mod:`formats.h5_safety`).
    """
    import xarray as xr

    from .h5_safety import check_self_contained

    check_self_contained(path, group or "/", allow_external=allow_external)
    from .schemas import schema_of
    from .schemas import validate as validate_schema

    try:
        ds = xr.open_dataset(
            path,
            group=group,
            engine="h5netcdf",
            drop_variables=drop_variables,
            decode_times=False,
            decode_timedelta=False,
        )
    except OSError as exc:
        raise StoreError(f"{path}:{group}: cannot be read ({exc})") from None
    if validate:
        schema = schema_of(ds, file=path, group=group)
        try:
            validate_schema(ds, schema, file=path, group=group)
        except Exception:
            ds.close()
            raise
    kind = str(ds.attrs.get("cgstore_kind"))
    if decode and kind in DECODERS:
        module, _, func = DECODERS[kind].partition(":")
        ds = getattr(importlib.import_module(module), func)(ds)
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
    )
    supports_groups = True

    def guess_can_open(self, filename_or_obj: Any) -> bool:
        """True for HDF5 files (by magic bytes) whose root carries ``cgstore_version``."""
        if not isinstance(filename_or_obj, str | os.PathLike):
            return False
        from .store import is_hdf5

        path = Path(filename_or_obj)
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
    ) -> Any:
        from .store import resolve_group

        path = _path_of(filename_or_obj)
        return open_group(
            path,
            resolve_group(path, group),
            drop_variables=drop_variables,
            validate=validate,
            decode=decode,
            allow_external=allow_external,
        )

    def open_groups_as_dict(  # type: ignore[override]
        self,
        filename_or_obj: Any,
        *,
        drop_variables: str | Iterable[str] | None = None,
        validate: bool = True,
        decode: bool = True,
        allow_external: bool = False,
    ) -> dict[str, Any]:
        import h5py
        import xarray as xr

        from .store import list_datasets, open_h5

        path = _path_of(filename_or_obj)
        with open_h5(path) as f:
            root_attrs = {
                k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()
            }
            del h5py
        groups: dict[str, Any] = {"/": xr.Dataset(attrs=root_attrs)}
        for info in list_datasets(path):
            groups[info.group] = open_group(
                path,
                info.group,
                drop_variables=drop_variables,
                validate=validate,
                decode=decode,
                allow_external=allow_external,
            )
        return groups

    def open_datatree(  # type: ignore[override]
        self, filename_or_obj: Any, **kwargs: Any
    ) -> Any:
        from xarray import DataTree

        return DataTree.from_dict(self.open_groups_as_dict(filename_or_obj, **kwargs))

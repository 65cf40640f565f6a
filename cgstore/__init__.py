"""cgstore: computer-graphics research data in chunked netCDF-4/HDF5.

The distribution installs one package, ``cgstore``, whose sub-packages are the
repository's top-level folders:

========================  ==================================================
``cgstore.formats``       files: schemas, the store, readers, xarray engine, VTK export
``cgstore.btfstore``      BTF algorithms (compression, sparse acquisition, enlargement)
``cgstore.sims``          SPH ice melting (``sims.sph``) and the gaze model (``sims.gaze``)
``cgstore.retrieval``     saliency, descriptors, index, search, evaluation
``cgstore.tools``         the ``cgstore`` command line (``python -m cgstore``)
========================  ==================================================

The common calls are re-exported here: :func:`open_dataset`, :func:`open_datatree`,
:func:`write_dataset`, :func:`convert`, :func:`inspect`, :func:`validate`.
Importing ``cgstore`` stays cheap; the heavy libraries load on first use.

Examples
--------
>>> import cgstore
>>> sorted(cgstore.KINDS)
['btf', 'btf_basis', 'btf_factors', 'descriptors', 'gaze', 'particles']
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

from .formats.errors import (
    CgstoreError,
    FormatError,
    NumericalError,
    ParameterError,
    SchemaError,
    StoreError,
)

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "KINDS",
    "CgstoreError",
    "FormatError",
    "NumericalError",
    "ParameterError",
    "SchemaError",
    "StoreError",
    "convert",
    "inspect",
    "list_datasets",
    "open_dataset",
    "open_datatree",
    "validate",
    "write_dataset",
]

#: The dataset kinds a store holds (one schema module each in ``cgstore.formats.schemas``).
KINDS = ("btf", "btf_factors", "btf_basis", "particles", "gaze", "descriptors")


def open_dataset(path: str | os.PathLike, group: str | None = None, **kwargs: Any) -> xr.Dataset:
    """One dataset of a store, lazy and schema-checked (``xr.open_dataset(engine="cgstore")``)."""
    from .formats import store

    return store.open_dataset(path, group, **kwargs)


def open_datatree(path: str | os.PathLike, **kwargs: Any) -> xr.DataTree:
    """Every dataset of a store as an ``xarray.DataTree`` (``engine="cgstore"``)."""
    import xarray as xr

    return xr.open_datatree(path, engine="cgstore", **kwargs)


def write_dataset(path: str | os.PathLike, group: str, ds: Any, **kwargs: Any) -> str:
    """Write one dataset into a new or existing store (:func:`.formats.store.write_dataset`)."""
    from .formats import store

    return store.write_dataset(path, group, ds, **kwargs)


def list_datasets(path: str | os.PathLike) -> list[Any]:
    """The ``(group, kind, version)`` of every dataset of a store."""
    from .formats import store

    return store.list_datasets(path)


def convert(source: str | os.PathLike, target: str | os.PathLike, **kwargs: Any) -> dict[str, Any]:
    """Convert between registered formats (:func:`.formats.convert.convert`)."""
    from .formats.convert import convert as _convert

    return _convert(source, target, **kwargs)


def inspect(path: str | os.PathLike, group: str | None = None, **kwargs: Any) -> dict[str, Any]:
    """What ``cgstore inspect --json`` prints: tree, dims, chunks, compression, schema status."""
    from .formats.inspect import describe_store

    return describe_store(path, group, **kwargs)


def validate(path: str | os.PathLike) -> dict[str, Any]:
    """Schema-check every dataset of a store (``cgstore validate``)."""
    from .formats.inspect import validate_store

    return validate_store(path)

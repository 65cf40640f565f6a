"""cgstore's own store files (netCDF-4/HDF5 with ``cgstore_kind`` groups)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..registry import FileFormat, register
from ..store import HDF5_MAGIC, list_datasets, open_dataset, write_datasets


def _sniff(path: Path, head: bytes) -> bool:
    import h5py

    with h5py.File(path, "r") as f:
        return "cgstore_version" in f.attrs


def read_store(
    path: Path,
    *,
    groups: list[str] | None = None,
    allow_external: bool | str = False,
    **_: Any,
) -> dict[str, Any]:
    """Every dataset (or the listed ``groups``) of a store, lazily, as dask arrays.

    Datasets are read as stored (``decode=False``): converting a ``btf_factors``
    store keeps the factors instead of expanding them into a full BTF. Data
    outside the file is refused unless ``allow_external`` (see
    :mod:`formats.h5_safety`).
    """
    from ..h5_safety import as_bool

    allow = as_bool(allow_external)
    wanted = [i.group for i in list_datasets(path)]
    if groups:
        from ..store import resolve_group

        wanted = [resolve_group(path, g) for g in groups]
    return {g: open_dataset(path, g, chunks={}, decode=False, allow_external=allow) for g in wanted}


def write_store(
    path: Path, datasets: Mapping[str, Any], *, overwrite: bool = False, **options: Any
) -> None:
    """Write datasets into a store atomically (chunks/compression options accepted).

    ``overwrite`` (``--force``) replaces the groups written and keeps the others.
    """
    write_datasets(path, datasets, if_exists="replace_group" if overwrite else "fail", **options)


FORMAT = register(
    FileFormat(
        name="cgstore",
        description="cgstore store (netCDF-4/HDF5, one validated dataset per group)",
        extensions=(".h5", ".hdf5", ".nc", ".cgs"),
        magic=(HDF5_MAGIC,),
        read=read_store,
        write=write_store,
        sniff=_sniff,
        priority=10,
        options=("chunks", "compression", "progress", "allow_external"),
    )
)

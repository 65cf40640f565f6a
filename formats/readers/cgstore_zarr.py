"""cgstore stores in Zarr v3 (a directory or an fsspec URL with a root ``zarr.json``)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..registry import FileFormat, register


def _sniff(path: Path, head: bytes) -> bool:
    from ..zarr_read import check_root

    if not (Path(path) / "zarr.json").is_file():
        return False
    check_root(path)
    return True


def read_store(path: Any, *, groups: list[str] | None = None, **_: Any) -> dict[str, Any]:
    """Every dataset (or the listed ``groups``) of a Zarr store, lazily, as stored (no decoding)."""
    from ..store import list_datasets, open_dataset, resolve_group

    wanted = [i.group for i in list_datasets(path)]
    if groups:
        wanted = [resolve_group(path, g) for g in groups]
    return {g: _coarse_dataset(open_dataset(path, g, chunks={}, decode=False)) for g in wanted}


def _coarse_dataset(ds: Any) -> Any:
    """``ds`` with dask blocks of many whole chunks (fewer, larger reads when copying)."""
    from ..zarr_store import copy_blocks

    for name, var in ds.variables.items():
        chunks = var.encoding.get("chunks")
        if var.ndim and chunks and hasattr(var.data, "rechunk"):
            blocks = copy_blocks(tuple(chunks), var.shape, var.dtype.itemsize)
            ds[name] = var.chunk(dict(zip(var.dims, blocks, strict=True)))
    return ds


def write_store(
    path: Any, datasets: Mapping[str, Any], *, overwrite: bool = False, **options: Any
) -> None:
    """Write datasets into a Zarr store, published atomically (``--force``: replace groups)."""
    from ..zarr_store import write_datasets

    write_datasets(path, datasets, if_exists="replace_group" if overwrite else "fail", **options)


FORMAT = register(
    FileFormat(
        name="zarr",
        description="cgstore store in Zarr v3 (a directory or URL, one group per dataset)",
        extensions=(".zarr",),
        read=read_store,
        write=write_store,
        sniff=_sniff,
        priority=10,
        options=("chunks", "compression", "progress", "half", "storage_options"),
    )
)

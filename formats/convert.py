"""Conversion between any two registered formats (the library side of ``cgstore convert``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from . import registry
from .compression import Compression, parse_chunks
from .errors import FormatError, ParameterError, StoreError


def _select(datasets: dict[str, Any], groups: list[str], source: Path) -> dict[str, Any]:
    if not groups:
        return datasets
    chosen: dict[str, Any] = {}
    for g in groups:
        key = "/" + g.strip("/")
        matches = {k: v for k, v in datasets.items() if k == key or k.startswith(key + "/")}
        if not matches:
            raise StoreError(
                f"{source}: no dataset group {key!r}; it has {', '.join(datasets) or 'none'}"
            )
        chosen.update(matches)
    return chosen


def _check_options(options: dict[str, Any], fmt: Any, flag: str, path: Path) -> None:
    """Refuse options the format does not declare (a misspelt one would be ignored)."""
    import difflib

    for key in options:
        if key in fmt.options:
            continue
        close = difflib.get_close_matches(key, fmt.options, n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        takes = ", ".join(fmt.options) or "none"
        raise ParameterError(
            f"{path}: {flag} {key}: format {fmt.name!r} has no such option "
            f"(it takes: {takes}){hint}"
        )


def _check_chunk_dims(chunks: dict[str, int], datasets: dict[str, Any]) -> None:
    """Refuse ``--chunks`` for dimensions no dataset has."""
    dims = sorted({str(d) for ds in datasets.values() for d in ds.dims})
    unknown = [d for d in chunks if d not in dims]
    if unknown:
        raise ParameterError(
            f"--chunks {unknown[0]}={chunks[unknown[0]]}: no dimension {unknown[0]!r} in the "
            f"datasets to convert (their dimensions: {', '.join(dims)})"
        )


def _target_exists(target: Any) -> bool:
    from .storage import is_url

    if not is_url(target):
        return Path(target).exists()
    from .zarr_store import _existing

    return _existing(target, None) != "none"


def convert(
    source: str | os.PathLike,
    target: str | os.PathLike,
    *,
    from_format: str | None = None,
    to_format: str | None = None,
    groups: list[str] | None = None,
    chunks: str | dict[str, int] | None = None,
    compression: str | Compression | None = None,
    overwrite: bool = False,
    read_options: dict[str, Any] | None = None,
    write_options: dict[str, Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Read ``source`` with its format and write the (selected) datasets to ``target``.

    Parameters
    ----------
    source, target
        Paths. ``target`` may equal ``source`` with ``overwrite`` (rewrite in place, atomic).
    from_format, to_format
        Registered format names; default: detected by content / chosen by extension.
    groups
        Keep only these dataset groups (and groups below them).
    chunks, compression
        Storage settings for cgstore targets (``"y=64,x=64"``, ``"gzip:6"``).
    overwrite
        Replace an existing ``target``.
    read_options, write_options
        Extra keyword options of the reader and writer.

    Returns
    -------
    dict
        ``{"format": name, "groups": [...]}`` of what was written.
    """
    from .storage import is_url, store_format

    source = source if is_url(source) else Path(source)
    target = target if is_url(target) else Path(target)
    if not overwrite and _target_exists(target):
        raise StoreError(f"{target}: already exists; pass --force to replace it")
    if isinstance(source, Path) and not source.exists():
        raise FormatError(f"{source}: no such file or directory")
    if from_format:
        in_fmt = registry.get(from_format)
    elif is_url(source):  # a store by URL: its content says HDF5 or Zarr
        in_fmt = registry.get("zarr" if store_format(source) == "zarr" else "cgstore")
    else:
        in_fmt = registry.detect(source)
    _check_options(read_options or {}, in_fmt, "--option", source)
    datasets = registry.read(source, in_fmt.name, **(read_options or {}))
    datasets = _select(datasets, list(groups or []), source)
    if not datasets:
        raise FormatError(f"{source}: nothing to convert (no datasets)")
    if chunks is not None:
        _check_chunk_dims(parse_chunks(chunks) if isinstance(chunks, str) else chunks, datasets)
    if to_format:
        out_fmt = registry.get(to_format)
    elif is_url(target):
        if store_format(target) != "zarr":
            raise ParameterError(
                f"{target}: cgstore writes to URLs in Zarr only; name the target *.zarr "
                "or pass --to zarr"
            )
        out_fmt = registry.get("zarr")
    else:
        out_fmt = registry.detect(target, for_writing=True)
    _check_options(write_options or {}, out_fmt, "--write-option", target)
    options = dict(write_options or {})
    storage = {
        "chunks": parse_chunks(chunks) if isinstance(chunks, str) else chunks,
        "compression": compression,
    }
    for key, value in storage.items():
        if value is None:
            continue
        if key not in out_fmt.options:
            raise FormatError(f"format {out_fmt.name!r} does not take --{key}")
        options[key] = value
    if "progress" in out_fmt.options:
        options["progress"] = progress
    try:
        registry.write(target, datasets, out_fmt.name, overwrite=overwrite, **options)
    finally:
        for ds in datasets.values():
            close = getattr(ds, "close", None)
            if close is not None:
                close()
    return {"format": out_fmt.name, "groups": list(datasets)}

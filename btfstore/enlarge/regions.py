"""Regions of stored BTFs: the region convention (``x0,y0,w,h``, :mod:`formats.regions`) and
the extent of a stored, linear-RGB ``btf`` that enlargement reads regions of.

Its own module so that the inputs (:mod:`.inputs`) and the constraints
(:mod:`.constraints`) share it without importing each other.
"""

from __future__ import annotations

import os
from typing import Any

from cgstore.formats.errors import ParameterError, where
from cgstore.formats.regions import Region, check_region, parse_region

__all__ = ["Region", "btf_dataset", "btf_extent", "check_region", "parse_region"]


def btf_dataset(path: str | os.PathLike, group: str | None) -> tuple[str, Any]:
    """Resolved group and the lazily opened ``btf`` dataset (linear RGB) of a store."""
    from cgstore.formats import store

    group = store.resolve_group(path, group)
    ds = store.open_dataset(path, group, chunks={})
    if ds.attrs.get("cgstore_kind") != "btf":
        kind = ds.attrs.get("cgstore_kind")
        ds.close()
        raise ParameterError(f"{where(path, group)}: is a {kind!r} dataset, expected 'btf'")
    if ds.attrs.get("color_space") != "linear_rgb":
        space = ds.attrs.get("color_space")
        ds.close()
        raise ParameterError(
            f"{where(path, group)}: color_space {space!r}, expected 'linear_rgb' (enlargement "
            "range-reduces the data itself)"
        )
    return group, ds


def btf_extent(path: str | os.PathLike, group: str | None) -> tuple[str, int, int]:
    """Resolved group and (height, width) of a stored ``btf``."""
    group, ds = btf_dataset(path, group)
    try:
        return group, int(ds.sizes["y"]), int(ds.sizes["x"])
    finally:
        ds.close()

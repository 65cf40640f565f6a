"""Regions of stored BTFs: the region convention (``x0,y0,w,h``, :mod:`formats.regions`) and
the extent of a stored BTF (:mod:`.source`) that enlargement reads regions of.

Its own module so that the inputs (:mod:`.inputs`) and the constraints
(:mod:`.constraints`) share it without importing each other.
"""

from __future__ import annotations

import os

from cgstore.formats.regions import Region, check_region, parse_region

__all__ = ["Region", "btf_extent", "check_region", "parse_region"]


def btf_extent(path: str | os.PathLike, group: str | None) -> tuple[str, int, int]:
    """Resolved group and (height, width) of a stored BTF (``btf`` or ``btf_factors``)."""
    from .source import BTFSource

    src = BTFSource.open(path, group)
    return src.group, src.height, src.width

"""UBO2003 BTFs: a zip of 8-bit JPEGs named by angles (Bonn BTF database 2003).

Names look like ``UBO2003/MANYFILES/tv030_pv030/00008 tl000 pl000 tv030
pv030.jpg``; the angles are parsed by pattern (see :mod:`._btf_images`). The
81 x 81 directions of the database come out as sorted (theta, phi) lists. The
JPEG values are linearised with the sRGB curve by default
(``linearize="srgb"``; a number means ``value ** gamma``, ``None`` keeps the
coded values / 255).

Examples
--------
>>> from cgstore.formats import registry
>>> registry.get("ubo2003").options
('linearize', 'group', 'quality')
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..registry import FileFormat, register
from ._btf_images import Linearize
from ._btf_zip import ZIP_MAGIC, read_zip, sniff_zip, write_zip

EXTENSIONS = (".jpg", ".jpeg")
PATTERN = "tl{tl} pl{pl} tv{tv} pv{pv}.jpg"


def read_ubo2003(
    path: Path, *, linearize: Linearize = "srgb", group: str | None = None, **_: Any
) -> dict[str, Any]:
    """Read a UBO2003 zip into ``{group: btf dataset}`` (lazy, float32 linear RGB)."""
    return read_zip(
        Path(path),
        EXTENSIONS,
        linearize=linearize,
        reader="ubo2003",
        sampling="UBO2003",
        group=group,
    )


def write_ubo2003(
    path: Path,
    datasets: Any,
    *,
    overwrite: bool = False,
    linearize: Linearize = "srgb",
    quality: int = 95,
    **_: Any,
) -> None:
    """Write a ``btf`` as a UBO2003-style zip of JPEGs (lossy; values clipped to [0, 1])."""
    write_zip(
        Path(path),
        datasets,
        overwrite=overwrite,
        pattern=PATTERN,
        ext=".jpg",
        linearize=linearize,
        quality=int(quality),
    )


FORMAT = register(
    FileFormat(
        name="ubo2003",
        description="UBO2003 BTF (zip of angle-named 8-bit JPEGs)",
        extensions=(".zip",),
        magic=(ZIP_MAGIC,),
        read=read_ubo2003,
        write=write_ubo2003,
        sniff=lambda path, head: sniff_zip(path, EXTENSIONS),
        options=("linearize", "group", "quality"),
    )
)

"""ATRIUM BTFs: a zip of Radiance ``.hdr`` images named by angles (Bonn BTF database).

The images are read with OpenCV; Radiance RGBE values are linear and HDR, so
nothing is linearised or clamped. RGBE shares one exponent per pixel, so a
channel is exact only to about 1/256 of the pixel's largest channel.

Examples
--------
>>> from cgstore.formats import registry
>>> registry.get("atrium").extensions
('.zip',)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..registry import FileFormat, register
from ._btf_zip import ZIP_MAGIC, read_zip, sniff_zip, write_zip

EXTENSIONS = (".hdr",)
PATTERN = "tl{tl} pl{pl} tv{tv} pv{pv}.hdr"


def read_atrium(path: Path, *, group: str | None = None, **_: Any) -> dict[str, Any]:
    """Read an ATRIUM zip into ``{group: btf dataset}`` (lazy, float32 linear HDR RGB)."""
    return read_zip(
        Path(path), EXTENSIONS, linearize=None, reader="atrium", sampling="ATRIUM", group=group
    )


def write_atrium(path: Path, datasets: Any, *, overwrite: bool = False, **_: Any) -> None:
    """Write a ``btf`` as a zip of Radiance HDR images."""
    write_zip(
        Path(path), datasets, overwrite=overwrite, pattern=PATTERN, ext=".hdr", linearize=None
    )


FORMAT = register(
    FileFormat(
        name="atrium",
        description="ATRIUM BTF (zip of angle-named Radiance HDR images)",
        extensions=(".zip",),
        magic=(ZIP_MAGIC,),
        read=read_atrium,
        write=write_atrium,
        sniff=lambda path, head: sniff_zip(path, EXTENSIONS),
        priority=1,
        options=("group",),
    )
)

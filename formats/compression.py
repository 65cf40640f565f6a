"""Chunk shapes and compression filters for stored variables.

Portability of the filters (who can read a file written with them):

===========  ==============================================================
``gzip``     everyone: netCDF-C (``ncdump``, netCDF4-python), h5py, HDF5
             tools, MATLAB, ParaView's netCDF/HDF5 readers. The default,
             with the shuffle filter (also universal).
``lzf``      h5py only (and tools built on it); fast, modest ratio.
``none``     everyone; fastest to read and write, largest files.
===========  ==============================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .errors import CgstoreError


@dataclass(frozen=True)
class Compression:
    """A compression setting for HDF5 datasets.

    Parameters
    ----------
    filter
        ``"gzip"``, ``"lzf"`` or ``"none"``.
    level
        gzip level 1-9.
    shuffle
        Apply the byte-shuffle filter before compressing.

    Examples
    --------
    >>> Compression.parse("gzip:6")
    Compression(filter='gzip', level=6, shuffle=True)
    >>> Compression.parse("none").h5py_options()
    {}
    """

    filter: str = "gzip"
    level: int = 4
    shuffle: bool = True

    @classmethod
    def parse(cls, text: str) -> Compression:
        """Parse ``gzip[:LEVEL][:noshuffle]``, ``lzf[:noshuffle]`` or ``none``."""
        parts = [p.strip().lower() for p in str(text).split(":") if p.strip()]
        if not parts:
            raise CgstoreError("empty compression setting; use gzip[:LEVEL], lzf or none")
        name, options = parts[0], parts[1:]
        if name not in ("gzip", "lzf", "none"):
            raise CgstoreError(
                f"unknown compression {name!r}; use gzip[:LEVEL][:noshuffle], lzf or none"
            )
        level, shuffle = 4, name != "none"
        for opt in options:
            if opt == "noshuffle":
                shuffle = False
            elif opt.isdigit() and name == "gzip" and 1 <= int(opt) <= 9:
                level = int(opt)
            else:
                raise CgstoreError(f"bad compression option {opt!r} in {text!r}")
        return cls(name, level, shuffle)

    def h5py_options(self) -> dict[str, Any]:
        """Keyword arguments for ``create_dataset``/``create_variable``."""
        if self.filter == "none":
            return {"shuffle": True} if self.shuffle else {}
        opts: dict[str, Any] = {"compression": self.filter, "shuffle": self.shuffle}
        if self.filter == "gzip":
            opts["compression_opts"] = self.level
        return opts

    def __str__(self) -> str:
        text = self.filter if self.filter != "gzip" else f"gzip:{self.level}"
        return text + ("" if self.shuffle or self.filter == "none" else ":noshuffle")


DEFAULT_COMPRESSION = Compression()


def parse_chunks(text: str) -> dict[str, int]:
    """Parse ``dim=n,dim=n`` into a mapping.

    Examples
    --------
    >>> parse_chunks("light=1, y=64")
    {'light': 1, 'y': 64}
    """
    chunks: dict[str, int] = {}
    for item in filter(None, (t.strip() for t in str(text).split(","))):
        dim, sep, value = item.partition("=")
        if not sep or not value.strip().isdigit() or int(value) < 1:
            raise CgstoreError(f"bad chunk setting {item!r}; expected DIM=N with N >= 1")
        chunks[dim.strip()] = int(value)
    return chunks


def chunk_shape(
    dims: tuple[str, ...],
    shape: tuple[int, ...],
    defaults: Mapping[str, int | None],
    overrides: Mapping[str, int] | None = None,
) -> tuple[int, ...]:
    """Chunk shape of a variable: overrides, then schema defaults, then the whole axis.

    Lengths are clipped to the axis size (at least 1, so empty unlimited axes
    still get a usable chunk).

    Examples
    --------
    >>> chunk_shape(("frame", "particle"), (0, 10), {"frame": 4, "particle": 16384})
    (4, 10)
    """
    out = []
    for dim, size in zip(dims, shape, strict=True):
        length = (overrides or {}).get(dim) or defaults.get(dim) or size
        if size > 0:
            length = min(length, size)
        out.append(max(1, int(length)))
    return tuple(out)

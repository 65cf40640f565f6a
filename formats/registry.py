"""Registry of file formats: cgstore's own, and every foreign format a reader knows.

Each foreign format lives in one module of :mod:`formats.readers` that calls
:func:`register` at import time with the format's name, extensions and magic
bytes (the meshio pattern). ``cgstore convert`` chooses a reader by content
first (magic bytes, then a format's own ``sniff``), by extension second;
``--from``/``--to`` override both.

A reader is ``read(path, **options) -> dict[group, xarray.Dataset]`` and ends
in a kind's validated ``from_numpy`` constructor; a writer is
``write(path, datasets, *, overwrite, **options) -> None`` and must be atomic
(use :func:`formats.store.atomic_file`).
"""

from __future__ import annotations

import importlib
import os
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .boundary import reading
from .errors import FormatError

Reader = Callable[..., dict[str, Any]]
Writer = Callable[..., None]


@dataclass(frozen=True)
class FileFormat:
    """One registered format.

    Parameters
    ----------
    name
        Short name used by ``--from``/``--to`` (e.g. ``"ubo2014"``).
    description
        One line for ``cgstore convert --help`` and errors.
    extensions
        Lower-case file extensions with the dot (``".btf"``); may be shared.
    magic
        Byte prefixes at offset 0 that identify the format.
    read, write
        Reader and writer (either may be ``None``).
    sniff
        Optional content test run when the magic matches (or when there is
        no magic): ``sniff(path, head_bytes) -> bool``.
    priority
        Tie-break among content matches: higher wins.
    options
        Names of the reader/writer keyword options, for ``convert --option``.
    """

    name: str
    description: str
    extensions: tuple[str, ...] = ()
    magic: tuple[bytes, ...] = ()
    read: Reader | None = None
    write: Writer | None = None
    sniff: Callable[[Path, bytes], bool] | None = None
    priority: int = 0
    options: tuple[str, ...] = field(default_factory=tuple)


_FORMATS: dict[str, FileFormat] = {}
_loaded = False
HEAD_BYTES = 4096


def register(fmt: FileFormat) -> FileFormat:
    """Add ``fmt``; a second format of the same name is an error (not a silent override)."""
    if fmt.name in _FORMATS and _FORMATS[fmt.name] is not fmt:
        raise ValueError(f"format {fmt.name!r} is registered twice")
    _FORMATS[fmt.name] = fmt
    return fmt


def _load_plugins() -> None:
    global _loaded
    if _loaded:
        return
    from . import readers

    for info in sorted(pkgutil.iter_modules(readers.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            importlib.import_module(f"{readers.__name__}.{info.name}")
    _loaded = True


def formats() -> dict[str, FileFormat]:
    """Every registered format, by name."""
    _load_plugins()
    return dict(sorted(_FORMATS.items()))


def get(name: str) -> FileFormat:
    """The format called ``name``, or a :class:`FormatError` listing the known ones."""
    known = formats()
    if name not in known:
        raise FormatError(f"unknown format {name!r}; known formats: {', '.join(known)}")
    return known[name]


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(HEAD_BYTES)
    except IsADirectoryError:
        return b""
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({exc.strerror})") from None


def detect(path: str | os.PathLike, *, for_writing: bool = False) -> FileFormat:
    """Choose the format of ``path``: by content first, then by extension.

    For writing (the file need not exist) only the extension is used.
    """
    path = Path(path)
    known = formats()
    if not for_writing:
        if not path.exists():
            raise FormatError(f"{path}: no such file or directory")
        head = _head(path) if path.is_file() else b""
        by_content = []
        for fmt in known.values():
            if fmt.read is None:
                continue
            magic_ok = any(head.startswith(m) for m in fmt.magic) if fmt.magic else None
            if magic_ok is False:
                continue
            if fmt.sniff is not None:
                try:
                    ok = fmt.sniff(path, head)
                except Exception:  # a sniff must never make detection crash
                    ok = False
                if ok:
                    by_content.append(fmt)
            elif magic_ok:
                by_content.append(fmt)
        if by_content:
            return max(by_content, key=lambda f: f.priority)
    ext = "".join(path.suffixes[-1:]).lower()
    by_ext = [
        f
        for f in known.values()
        if ext in f.extensions and (f.write if for_writing else f.read) is not None
    ]
    if by_ext:
        return max(by_ext, key=lambda f: f.priority)
    role = "--to" if for_writing else "--from"
    choices = [n for n, f in known.items() if (f.write if for_writing else f.read)]
    raise FormatError(
        f"{path}: cannot tell its format from its {'name' if for_writing else 'content or name'}; "
        f"pass {role} with one of: {', '.join(choices)}"
    )


def read(path: str | os.PathLike, fmt: str | None = None, **options: Any) -> dict[str, Any]:
    """Read ``path`` into ``{group: Dataset}`` with the named or detected format."""
    spec = get(fmt) if fmt else detect(path)
    if spec.read is None:
        raise FormatError(f"format {spec.name!r} cannot be read, only written")
    from .storage import is_url

    if is_url(path):  # a store by URL (HDF5 or Zarr through fsspec)
        return spec.read(path, **options)
    if not Path(path).exists():
        raise FormatError(f"{path}: no such file or directory")
    with reading(path, f"reading it as {spec.name!r}"):
        return spec.read(Path(path), **options)


def write(
    path: str | os.PathLike,
    datasets: Mapping[str, Any],
    fmt: str | None = None,
    *,
    overwrite: bool = False,
    **options: Any,
) -> FileFormat:
    """Write ``{group: Dataset}`` to ``path`` with the named or extension-chosen format."""
    spec = get(fmt) if fmt else detect(path, for_writing=True)
    if spec.write is None:
        writable = [n for n, f in formats().items() if f.write]
        raise FormatError(
            f"format {spec.name!r} cannot be written; writable formats: {', '.join(writable)}"
        )
    from .storage import is_url

    spec.write(path if is_url(path) else Path(path), datasets, overwrite=overwrite, **options)
    return spec

"""HDF5 content that reaches outside its own file, refused unless the user allows it.

Three HDF5 features make a file read bytes it does not hold: external raw
storage (a dataset whose data lives in other files, e.g. ``/etc/passwd``),
external links (a group member that is an object of another file) and virtual
datasets (a dataset mapped from datasets of other files). A store that uses
them would copy, on ``convert``, whatever those point at. cgstore refuses them
by default; ``allow_external=True`` (``--option allow_external=true``) allows
them for the user's own files.
"""

from __future__ import annotations

import contextlib
from typing import Any

from .errors import ParameterError, RefusedContentError

ALLOW_HINT = "pass --option allow_external=true (allow_external=True) if you trust the file"


def as_bool(value: object, name: str = "allow_external") -> bool:
    """``True``/``False`` from a keyword or a ``--option`` string (true/false/1/0/yes/no)."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off", "", "none"):
        return False
    raise ParameterError(f"option {name!r} is {value!r}, expected true or false")


def external_references(group: Any) -> list[str]:
    """Every external link, externally stored dataset and virtual dataset below ``group``.

    Each entry is ``"<object path>: <what it points at>"``. Soft links are
    followed by HDF5 within the file and are not reported.
    """
    import h5py

    found: list[str] = []
    stack = [group]
    seen: set[str] = set()
    while stack:
        node = stack.pop()
        for name in node:
            link = node.get(name, getlink=True)
            path = f"{node.name.rstrip('/')}/{name}"
            if isinstance(link, h5py.ExternalLink):
                found.append(f"{path}: external link to {link.filename}:{link.path}")
                continue
            if isinstance(link, h5py.SoftLink):
                continue
            obj = node[name]
            if isinstance(obj, h5py.Group):
                if path not in seen:
                    seen.add(path)
                    stack.append(obj)
            elif isinstance(obj, h5py.Dataset):
                if obj.external:
                    files = sorted({str(e[0]) for e in obj.external})
                    found.append(f"{path}: data stored in external file(s) {', '.join(files)}")
                if obj.is_virtual:
                    files = sorted({str(m.file_name) for m in obj.virtual_sources()})
                    found.append(f"{path}: virtual dataset mapped from {', '.join(files)}")
    return found


def check_self_contained(
    source: Any, group: str = "/", *, allow_external: object = False, label: str | None = None
) -> None:
    """Refuse ``group`` of an HDF5 file if it reads data from outside the file.

    Parameters
    ----------
    source
        An HDF5 file: a path, or an open :class:`h5py.File` (for file-like and
        remote stores, which have no path to reopen).
    group
        The group that is about to be read (its whole subtree is checked).
    allow_external
        Allow external links, external storage and virtual datasets.
    label
        The file's name in messages (default: ``source``).

    Raises
    ------
    RefusedContentError
        Naming the first offending object and what it points at.
    """
    if as_bool(allow_external):
        return
    from .store import open_h5

    path = label or (source.filename if hasattr(source, "filename") else source)
    opened = contextlib.nullcontext(source) if hasattr(source, "visititems") else open_h5(source)
    with opened as f:
        if group.strip("/") and group not in f:
            return  # the caller reports the missing group
        found = external_references(f[group] if group.strip("/") else f)
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise RefusedContentError(
            f"{path}: {found[0]}{more}; reading data from outside the file is refused by "
            f"default: {ALLOW_HINT}"
        )

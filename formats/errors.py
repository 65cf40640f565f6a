"""The one exception hierarchy of cgstore.

Every error a user can cause derives from :class:`CgstoreError`; the CLI turns
those into a one-line message and exit code 1. Messages name the file, the
group and the variable involved, say what was expected and what was found, and
where possible suggest the fix.
"""

from __future__ import annotations


class CgstoreError(Exception):
    """Base class of every error cgstore raises on purpose."""


class StoreError(CgstoreError):
    """A store file cannot be opened, found, written or replaced as asked."""


class FormatError(CgstoreError):
    """A file is not in the format it claims (or was told) to be, or is damaged."""


class SchemaError(CgstoreError):
    """A dataset does not match the schema declared for its kind."""


class ParameterError(CgstoreError, ValueError):
    """An argument (a library parameter or a command-line option) is out of its allowed range."""


class NumericalError(CgstoreError):
    """A computation produced NaN/Inf, lost conditioning, or failed to converge."""


def where(file: object = None, group: str | None = None, variable: str | None = None) -> str:
    """Format a location prefix such as ``'demo.h5:/btf/leather01: variable 'reflectance''``.

    Parameters
    ----------
    file
        Path of the file, or ``None`` when the data is in memory.
    group
        Group path inside the file.
    variable
        Variable name.

    Examples
    --------
    >>> where("a.h5", "/btf/x", "reflectance")
    "a.h5:/btf/x: variable 'reflectance'"
    """
    parts = []
    head = str(file) if file is not None else "<in memory>"
    if group is not None:
        head += ":" + ("/" + group.strip("/"))
    parts.append(head)
    if variable is not None:
        parts.append(f"variable {variable!r}")
    return ": ".join(parts)


class DamagedFileError(FormatError):
    """A file is truncated or corrupt: a checksum, a filter, a length or a structure is wrong."""


class UnsupportedFeatureError(FormatError):
    """A file is valid but uses a feature of its format that cgstore does not read."""


class RefusedContentError(FormatError):
    """A file is refused on purpose: it points outside itself or asks for too much memory.

    The message names the option that allows it (e.g. ``allow_external=true``)
    when the content is legitimate for the user's own files.
    """

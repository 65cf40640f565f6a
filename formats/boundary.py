"""The reader boundary: the one place where third-party exceptions become cgstore errors.

Readers call h5py, netCDF, zipfile, csv, struct, PIL, ezc3d... on files that
may be damaged or hostile. Nothing inside a reader has to catch those
libraries' exceptions: :func:`reading` wraps the registry's read path and the
lazy block reads of a copy, and turns whatever escapes into a
:class:`~formats.errors.FormatError` subclass whose message names the file,
what was being read and what failed. A :class:`~formats.errors.CgstoreError`
passes through unchanged; the original exception stays chained
(``--debug`` shows it).
"""

from __future__ import annotations

import contextlib
import csv
import os
import struct
import zipfile
import zlib
from collections.abc import Iterator

from .errors import CgstoreError, DamagedFileError, FormatError, RefusedContentError

#: Exceptions that mean "the bytes are not what the format says": damaged or truncated.
DAMAGE = (
    zipfile.BadZipFile,
    zlib.error,
    struct.error,
    EOFError,
    UnicodeDecodeError,
    csv.Error,
    OSError,
    RuntimeError,
    KeyError,
    ValueError,
    IndexError,
    OverflowError,
)


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or "no message"
    if len(text) > 240:
        text = text[:237] + "..."
    return f"{type(exc).__name__}: {text}"


def translate(exc: BaseException, path: object, what: str) -> CgstoreError:
    """The cgstore error for ``exc`` raised while reading ``what`` of ``path``.

    Parameters
    ----------
    exc
        The exception a library raised.
    path
        The file being read.
    what
        What was being done, e.g. ``"reading it as 'netcdf'"`` or
        ``"reading variable 'U' chunk (0, 2)"``.

    Examples
    --------
    >>> str(translate(zlib.error("bad"), "a.btf", "reading chunk 3"))
    'a.btf: reading chunk 3 failed, the file is damaged or truncated (error: bad)'
    """
    if isinstance(exc, CgstoreError):
        return exc
    if isinstance(exc, MemoryError):
        return RefusedContentError(
            f"{path}: {what} needs more memory than this process may use; "
            "the file is damaged or declares sizes far beyond its content"
        )
    if isinstance(exc, DAMAGE):
        return DamagedFileError(
            f"{path}: {what} failed, the file is damaged or truncated ({_reason(exc)})"
        )
    return FormatError(f"{path}: {what} failed ({_reason(exc)})")


@contextlib.contextmanager
def reading(path: str | os.PathLike | None, what: str = "reading it") -> Iterator[None]:
    """Translate every exception raised in the block (see :func:`translate`).

    ``KeyboardInterrupt``, ``SystemExit`` and generator exits pass through.
    """
    try:
        yield
    except CgstoreError:
        raise
    except (Exception, MemoryError) as exc:
        raise translate(exc, path if path is not None else "<in memory>", what) from exc

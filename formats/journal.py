"""An undo journal for in-place HDF5 writes: a killed update is rolled back byte for byte.

HDF5 does not promise crash consistency of in-place metadata writes outside
SWMR: measured (``tests/formats/test_inplace_kill.py``), killing an update at
some of its writes leaves a superblock whose end-of-allocation address lags
behind objects already linked, or a header whose space was reused, and then
h5py, ``ncdump`` and ``h5dump`` refuse the file. So the in-place writer opens
the store through :class:`JournaledFile` (h5py's ``fileobj`` driver), which

- before the first write, records the file's size, device and inode in the
  journal ``.NAME.cgstore-journal`` beside it;
- before it overwrites any byte that existed when the update began, appends
  the old bytes to the journal (offset, length, CRC-32, bytes) and, with
  ``durable``, fsyncs the journal;
- writes past the old end freely, and never truncates below it.

The update commits by deleting the journal (after an fsync of the store).
While a journal whose writer is gone exists, :func:`recover` (called by every
cgstore reader and writer before it opens the store) puts the old bytes back
and truncates the file to its old size: the store is then the file as it was
before the update, byte for byte. A journal record cut short by the kill is
ignored: its overwrite had not started.
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
import zlib
from pathlib import Path

from .errors import StoreError
from .inplace import pid_alive

MAGIC = b"CGJRNL01"
_HEADER = struct.Struct("<8sqqqq")  # magic, pid, old size, st_dev, st_ino
_RECORD = struct.Struct("<qqI")  # offset, length, crc32


def journal_path(path: str | os.PathLike) -> Path:
    """The journal of store ``path``: ``.NAME.cgstore-journal`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}.cgstore-journal")


class JournaledFile(io.FileIO):
    """The store file, opened read-write and locked, journaling what it overwrites.

    Parameters
    ----------
    path
        Store file.
    durable
        Fsync the journal before each overwrite, so a power loss (not only a
        kill) leaves a journal that restores the file.

    Raises
    ------
    BlockingIOError
        Another process holds the file (an HDF5 reader or writer's lock).
    """

    def __init__(self, path: str | os.PathLike, *, durable: bool = True) -> None:
        import fcntl  # POSIX only, like HDF5's own file locks

        super().__init__(os.fspath(path), "r+")
        try:
            fcntl.flock(self.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            super().close()
            raise
        self.store_path = Path(path)
        self.durable = durable
        st = os.fstat(self.fileno())
        self.old_size = st.st_size
        self._covered: list[tuple[int, int]] = []  # journaled [start, end) ranges, merged
        self._journal_path = journal_path(path)
        self._journal = open(self._journal_path, "wb")  # noqa: SIM115 (kept open for the update)
        self._journal.write(_HEADER.pack(MAGIC, os.getpid(), self.old_size, st.st_dev, st.st_ino))
        self._sync_journal(force=True)
        fsync_directory(self._journal_path.parent)

    # ------------------------------------------------------------------ journaling
    def _sync_journal(self, *, force: bool = False) -> None:
        self._journal.flush()
        if self.durable or force:
            os.fsync(self._journal.fileno())

    def _uncovered(self, start: int, end: int) -> list[tuple[int, int]]:
        """The parts of ``[start, end)`` not yet journaled."""
        out, at = [], start
        for a, b in self._covered:
            if b <= at or a >= end:
                continue
            if a > at:
                out.append((at, a))
            at = max(at, b)
        if at < end:
            out.append((at, end))
        return out

    def _cover(self, start: int, end: int) -> None:
        merged = []
        for a, b in sorted([*self._covered, (start, end)]):
            if merged and a <= merged[-1][1]:
                merged[-1] = (merged[-1][0], max(merged[-1][1], b))
            else:
                merged.append((a, b))
        self._covered = merged

    def _save_old_bytes(self, start: int, end: int) -> None:
        end = min(end, self.old_size)
        if start >= end:
            return
        parts = self._uncovered(start, end)
        if not parts:
            return
        for a, b in parts:
            old = os.pread(self.fileno(), b - a, a)
            self._journal.write(_RECORD.pack(a, len(old), zlib.crc32(old)) + old)
            self._cover(a, b)
        self._sync_journal()

    def write(self, data) -> int:  # type: ignore[override]
        at = self.tell()
        self._save_old_bytes(at, at + len(data))
        return super().write(data)

    def truncate(self, size: int | None = None) -> int:
        size = self.tell() if size is None else size
        # HDF5 cuts the file to its end of allocation at close; never below the old end
        return super().truncate(max(size, self.old_size))

    # ------------------------------------------------------------------ ending
    def commit(self) -> None:
        """The update is complete: make it durable and drop the journal."""
        os.fsync(self.fileno())
        self._journal.close()
        self._journal_path.unlink(missing_ok=True)
        fsync_directory(self._journal_path.parent)

    def roll_back(self) -> None:
        """Undo this update now, still holding the lock: the file is the old one again."""
        self._journal.flush()
        self._journal.close()
        _roll_back_locked(self.store_path, self.fileno(), self._journal_path)

    def close(self) -> None:
        if not self._journal.closed:
            self._journal.close()
        super().close()


def fsync_directory(directory: Path) -> None:
    """Make a rename or unlink inside ``directory`` durable (a power loss keeps it)."""
    with contextlib.suppress(OSError):
        fd = os.open(directory if str(directory) else ".", os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _records(data: bytes, start: int) -> list[tuple[int, bytes]]:
    """Complete, intact records of a journal body; a torn tail ends the list."""
    out, at = [], start
    while at + _RECORD.size <= len(data):
        offset, length, crc = _RECORD.unpack_from(data, at)
        body = data[at + _RECORD.size : at + _RECORD.size + length]
        if length < 0 or len(body) != length or zlib.crc32(body) != crc:
            break
        out.append((offset, body))
        at += _RECORD.size + length
    return out


def recover(path: str | os.PathLike, *, wait_s: float = 5.0) -> bool:
    """Roll back the update a killed writer left in ``path``; whether one was rolled back.

    The store's exclusive lock is taken first: a writer holds it for its
    whole update, so a journal found under the lock is a dead writer's. When
    the lock is held and the journal's writer runs, its update is in
    progress and nothing is done; when readers hold it, this retries for
    ``wait_s`` (one of them may be rolling it back), then gives up. A journal that belongs to
    another file (the store was replaced as a whole since) is deleted.

    Raises
    ------
    StoreError
        A killed update must be rolled back and cannot be here (the file is
        not writable, or held open by another process for ``wait_s``).
    """
    import time

    path = Path(path)
    jpath = journal_path(path)
    deadline = time.monotonic() + wait_s
    while True:
        if not jpath.exists():
            return False
        import fcntl

        try:
            fd = os.open(path, os.O_RDWR)
        except FileNotFoundError:
            jpath.unlink(missing_ok=True)
            return False
        except OSError as exc:
            raise StoreError(
                f"{path}: an update was killed half way and its journal {jpath.name} must be "
                f"rolled back, but the file cannot be opened for writing ({exc})"
            ) from None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                if _writer_alive(jpath):  # a live update holds the file: not ours to undo
                    return False
                if time.monotonic() > deadline:
                    raise StoreError(
                        f"{path}: an update was killed half way; it is rolled back when no "
                        "other process holds the file open (retry)"
                    ) from None
                time.sleep(0.05)
                continue
            return _roll_back_locked(path, fd, jpath)
        finally:
            os.close(fd)


def _writer_alive(jpath: Path) -> bool:
    """Whether the process that wrote journal ``jpath`` still runs."""
    try:
        with open(jpath, "rb") as fh:
            head = fh.read(_HEADER.size)
    except OSError:
        return False
    if len(head) < _HEADER.size:
        return False
    magic, pid = _HEADER.unpack(head)[:2]
    return magic == MAGIC and pid_alive(pid)


def _roll_back_locked(path: Path, fd: int, jpath: Path) -> bool:
    try:
        data = jpath.read_bytes()
    except FileNotFoundError:  # rolled back by another process meanwhile
        return False
    if len(data) < _HEADER.size:  # killed while writing the header: the file is untouched
        jpath.unlink(missing_ok=True)
        return False
    magic, _pid, old_size, dev, ino = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise StoreError(f"{path}: {jpath.name} is not a cgstore journal; move it away")
    st = os.fstat(fd)
    if (st.st_dev, st.st_ino) != (dev, ino):  # not this file's journal
        jpath.unlink(missing_ok=True)
        return False
    for offset, body in _records(data, _HEADER.size):
        os.pwrite(fd, body, offset)
    os.ftruncate(fd, old_size)
    os.fsync(fd)
    jpath.unlink()
    fsync_directory(jpath.parent)
    return True

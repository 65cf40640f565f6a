"""In-place updates of an HDF5 store: stage under a hidden name, publish by moving links.

Adding one dataset to a store must cost O(that dataset), not a copy of the
file. An in-place update (:func:`cgstore.formats.store.update`) therefore
writes every new group below a hidden *staging* group at the root,
``/.cgstore-tmp-PID-XXXXXXXX/new/I/data``, and publishes it at the end by
moving its link to the final name (``H5Lmove``; the objects stay where they
are). Replacing a group first moves the old one into the staging group
(``.../old/I/data``, with the target's name in the attribute ``target`` of
``.../old/I``) and deletes it only after the new group is linked.

What a kill leaves, and who cleans it:

- killed while staging: the hidden group only; readers never list anything
  below a name that starts with :data:`HIDDEN_PREFIX`, and the next writer
  deletes it (:func:`recover`);
- killed between moving an old group away and linking its replacement (two
  metadata writes apart): the group is absent until the next writer moves
  the old one back (:func:`recover` rolls back to the old dataset);
- killed after linking: the next writer deletes the hidden old copy.

Groups other than the target are never written: new objects are allocated
past the end of the file as it was when the writer opened it (HDF5 does not
keep free space across closes unless a file was created to), and the only
existing metadata touched are the link tables of the parent groups and the
superblock. HDF5 does not promise crash consistency of those in-place
metadata writes; ``tests/formats/test_inplace_kill.py`` kills the writer
before and in the middle of every one of its writes and checks the result.

Freed space is not reclaimed in place: a replaced group's bytes stay in the
file. :func:`storage_report` measures the waste; :func:`repack` copies the
visible groups into a compact new file.
"""

from __future__ import annotations

import contextlib
import os
import re
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Root-level names that start with this are a writer's staging groups, never datasets.
HIDDEN_PREFIX = ".cgstore-tmp-"
_STAGING_RE = re.compile(rf"^{re.escape(HIDDEN_PREFIX)}(?P<pid>\d+)-[0-9a-f]{{8}}$")


def is_hidden(name: str) -> bool:
    """Whether an HDF5 path lies below a staging group (``/.cgstore-tmp-...``)."""
    return any(part.startswith(HIDDEN_PREFIX) for part in name.split("/"))


def staging_name() -> str:
    """A fresh staging group name of this process: ``/.cgstore-tmp-PID-XXXXXXXX``."""
    return f"/{HIDDEN_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (this one, or one we may not signal, counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


def _checkpoint(name: str) -> None:
    """A named point of an in-place update (tests replace this to kill the writer there)."""


def superblock_version(path: str | os.PathLike) -> int:
    """The HDF5 superblock version of ``path`` (byte 8 after the signature at offset 0).

    Versions 0 and 2 (HDF5 1.8 format) keep no "open for writing" flag; version 3
    (HDF5 1.10, SWMR) does, and a killed writer leaves it set until ``h5clear -s``.
    """
    with open(path, "rb") as fh:
        head = fh.read(9)
    return head[8] if len(head) == 9 else -1


@dataclass(frozen=True)
class Staged:
    """One group written under the staging group, waiting to be published."""

    target: str
    index: int

    def new(self, staging: str) -> str:
        return f"{staging}/new/{self.index}/data"

    def old(self, staging: str) -> str:
        return f"{staging}/old/{self.index}/data"


def _flush(f: Any) -> None:
    f.flush()


def _ensure_parents(f: Any, target: str) -> None:
    """Create the missing ancestors of ``target`` (as h5netcdf would: link order tracked)."""
    node = f["/"]
    for part in target.strip("/").split("/")[:-1]:
        node = node[part] if part in node else node.create_group(part, track_order=True)


def hold_metadata(f: Any) -> None:
    """Keep HDF5's changed metadata in memory until the next explicit flush of ``f``.

    HDF5's metadata cache writes entries out whenever it evicts them, in no
    particular order: a link from the root to the staging group can reach
    the disk long before the staging group itself. With evictions off, the
    old file's metadata on disk stays as it was while new groups are staged
    (only their raw chunks, past the old end, are written), and changes reach
    the disk together at the flushes of :func:`publish`.
    """
    config = f.id.get_mdc_config()
    config.incr_mode = 0  # H5C_incr__off: evictions can only be disabled with a fixed size
    config.flash_incr_mode = 0
    config.decr_mode = 0
    config.evictions_enabled = False
    f.id.set_mdc_config(config)


def publish(f: Any, staging: str, items: list[Staged]) -> None:
    """Move every staged group to its target, then delete the staging group.

    ``f`` is the store's :class:`h5py.File`, open for writing, with every
    staged group written and flushed.
    """
    for item in items:
        _ensure_parents(f, item.target)
        if item.target in f:
            holder = f.require_group(f"{staging}/old/{item.index}")
            holder.attrs["target"] = item.target
            _flush(f)
            _checkpoint("before-move-old")
            f.move(item.target, item.old(staging))
            _flush(f)
            _checkpoint("old-moved-away")
        f.move(item.new(staging), item.target)
        _flush(f)
        _checkpoint("new-linked")
    del f[staging]
    _flush(f)
    _checkpoint("staging-deleted")


def roll_back(f: Any, staging: str) -> list[str]:
    """Undo an unfinished update whose staging group is ``staging``; the targets restored.

    Every old group whose target is absent is moved back to it; then the
    staging group (new groups not yet published, old groups already replaced)
    is deleted.
    """
    restored = []
    if staging not in f:
        return restored
    old = f[staging].get("old")
    for key in list(old) if old is not None else []:
        holder = old[key]
        target = holder.attrs.get("target")
        target = target.decode() if isinstance(target, bytes) else target
        if isinstance(target, str) and "data" in holder and target not in f:
            _ensure_parents(f, target)
            f.move(f"{holder.name}/data", target)
            _flush(f)
            restored.append(target)
    del f[staging]
    _flush(f)
    return restored


def stale_staging_groups(f: Any, *, locked: bool) -> list[str]:
    """Staging groups at the root of ``f`` whose writer is gone.

    With the HDF5 file lock held for writing (``locked``), no other writer
    can be running, so every staging group is stale; without it, those of
    live processes are kept.
    """
    found = []
    for name in list(f["/"]):
        m = _STAGING_RE.match(name)
        if m is None and not name.startswith(HIDDEN_PREFIX):
            continue
        if locked or m is None or not pid_alive(int(m["pid"])):
            found.append("/" + name)
    return found


def recover(f: Any, *, locked: bool = True) -> list[str]:
    """Clean what killed writers left in ``f``: the targets restored (see :func:`roll_back`)."""
    restored = []
    for staging in stale_staging_groups(f, locked=locked):
        restored += roll_back(f, staging)
    return restored


def file_locking_enabled() -> bool:
    """Whether HDF5 locks files (``HDF5_USE_FILE_LOCKING`` unset or not FALSE)."""
    return os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() not in ("FALSE", "0", "NO")


@contextlib.contextmanager
def shared_lock(path: Path) -> Iterator[bool]:
    """Hold a shared ``flock`` on ``path`` (what HDF5 readers hold); yields whether it was got.

    HDF5 writers hold an exclusive one, so getting it means no writer is in
    the file, and none can start while it is held.
    """
    import fcntl

    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- free space


@dataclass(frozen=True)
class StorageReport:
    """Where the bytes of a store file go.

    ``file_bytes``: size on disk; ``data_bytes``: bytes of every dataset's
    stored (compressed) chunks; ``metadata_bytes``: object headers, B-trees,
    heaps and the superblock; ``wasted_bytes``: the rest, space freed by
    deleted or replaced groups that HDF5 does not reuse.
    """

    file_bytes: int
    data_bytes: int
    metadata_bytes: int

    @property
    def wasted_bytes(self) -> int:
        return max(0, self.file_bytes - self.data_bytes - self.metadata_bytes)

    @property
    def wasted_fraction(self) -> float:
        return self.wasted_bytes / self.file_bytes if self.file_bytes else 0.0


def _metadata_bytes(f: Any) -> int:
    """Object header space plus B-tree/heap storage of every object reachable in ``f``."""
    import h5py

    total = 0
    seen: set[int] = set()

    def visit(_name: str, obj: Any) -> None:
        nonlocal total
        info = h5py.h5o.get_info(obj.id)
        if info.addr in seen:
            return
        seen.add(info.addr)
        native = h5py.h5o.get_native_info(obj.id) if hasattr(h5py.h5o, "get_native_info") else info
        hdr = getattr(native, "hdr", None)
        if hdr is not None:
            total += int(hdr.space.total)
        meta = getattr(native, "meta_size", None)
        if meta is not None:
            total += int(meta.obj.index_size + meta.obj.heap_size)
            total += int(meta.attr.index_size + meta.attr.heap_size)

    visit("/", f["/"])
    f.visititems(visit)
    return total + 2048  # superblock, root symbol table entry, driver slack


def storage_report(path: str | os.PathLike) -> StorageReport:
    """Measure ``path``: file size, stored data, metadata, and (derived) wasted bytes."""
    import h5py

    path = Path(path)
    data = 0
    with h5py.File(path, "r") as f:

        def visit(_name: str, obj: Any) -> None:
            nonlocal data
            if isinstance(obj, h5py.Dataset):
                data += int(obj.id.get_storage_size())

        f.visititems(visit)
        metadata = _metadata_bytes(f)
    return StorageReport(path.stat().st_size, data, metadata)


#: An in-place update repacks instead (a compact copy) once this fraction of the file is waste.
REPACK_WASTE_FRACTION = 0.5
#: ... and the waste is at least this many bytes (small stores are not worth it).
REPACK_MIN_WASTE_BYTES = 64 * 2**20


def needs_repack(report: StorageReport) -> bool:
    """Whether an update should rewrite the file compactly (see :data:`REPACK_WASTE_FRACTION`)."""
    return (
        report.wasted_fraction > REPACK_WASTE_FRACTION
        and report.wasted_bytes >= REPACK_MIN_WASTE_BYTES
    )


def _scale_names(src: Any) -> dict[str, list[list[str]]]:
    """``{dataset path: [[scale path, ...] per dimension]}`` of every dataset of ``src``."""
    import h5py

    found: dict[str, list[list[str]]] = {}

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset) and "DIMENSION_LIST" in obj.attrs:
            found["/" + name] = [
                [src[ref].name for ref in refs] for refs in obj.attrs["DIMENSION_LIST"]
            ]

    src.visititems(visit)
    return found


def copy_visible(src: Any, dst: Any, skip: Callable[[str], bool] = is_hidden) -> None:
    """Copy root attributes and every root member of ``src`` not hidden into ``dst`` (h5py files).

    ``H5Ocopy`` copies each member with its chunks as stored (no
    recompression) but not the object references of the dimension-scale
    attributes (``DIMENSION_LIST``, ``REFERENCE_LIST``): they still hold
    addresses in ``src``, so every scale is attached again by name.
    """
    for key, value in src.attrs.items():
        dst.attrs[key] = value
    scales = {k: v for k, v in _scale_names(src).items() if not skip(k)}
    for name in src:
        if not skip(name):
            src.copy(src[name], dst, name=name)
    for path, per_dim in scales.items():
        for names in per_dim:
            for scale in names:
                if "REFERENCE_LIST" in dst[scale].attrs:
                    del dst[scale].attrs["REFERENCE_LIST"]
        del dst[path].attrs["DIMENSION_LIST"]
    for path, per_dim in scales.items():
        dset = dst[path]
        for axis, names in enumerate(per_dim):
            for scale in names:
                dset.dims[axis].attach_scale(dst[scale])

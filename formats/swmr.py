"""HDF5 streaming and SWMR (single writer, multiple readers) for any kind of dataset.

A store created with :data:`SWMR_LIBVER` (HDF5 1.10 format bounds, superblock
3) can be kept open by one writer in SWMR mode while any number of readers
open it through :func:`open_prefix`. The bounds are pinned to ``v110`` at both
ends, the format SWMR needs and no newer: an h5py built on HDF5 2.0 with
``libver="latest"`` would write objects HDF5 1.10 tools (``h5dump`` 1.10.8,
``ncdump`` 4.9) cannot read.

What streaming along an unlimited dimension needs, and lives here:

- :class:`SwmrAppender`: open once, append one index of every variable along
  the dimension, the *clock* variable last, flush after each;
- :func:`open_prefix`: a whole-index prefix of a store being appended to;
- :func:`when_unlocked`: retry a call while another process holds the HDF5
  file lock (the non-SWMR writers open the file per append);
- :func:`clear_status_flags`: what ``h5clear -s`` does after a killed SWMR
  writer (plain readers refuse the file until then), with :func:`lookup3`,
  HDF5's metadata checksum.

What a simulation keeps (checkpoint records, resume) stays with the
simulation (e.g. :mod:`cgstore.sims.sph.swmr`).
"""

from __future__ import annotations

import contextlib
import os
import struct
import time as _time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import store
from .errors import StoreError, where

if TYPE_CHECKING:
    import xarray as xr

#: h5py ``libver`` bounds of SWMR stores: HDF5 1.10 format, readable by HDF5 >= 1.10 tools.
SWMR_LIBVER = ("v110", "v110")
SIGNATURE = b"\x89HDF\r\n\x1a\n"


def stream_variables(group: Any, dim: str = "frame") -> list[str]:
    """Names of the h5py datasets of ``group`` whose first dimension is ``dim``."""
    out = []
    for name, dset in group.items():
        if not hasattr(dset, "dims") or name == dim or not dset.ndim:
            continue
        scales = dset.dims[0]
        if len(scales) and scales[0].name.rsplit("/", 1)[-1] == dim:
            out.append(name)
    return sorted(out)


@contextlib.contextmanager
def create(path: str | os.PathLike, *, overwrite: bool = False) -> Iterator[store.StoreWriter]:
    """Create a SWMR-capable store atomically (:func:`cgstore.formats.store.create`).

    Write streamed variables with one index per chunk along the streamed
    dimension (``chunks={"frame": 1}``): an append then writes new chunks
    and never rewrites (and so relocates) a compressed chunk a reader may be
    reading.
    """
    with store.create(path, overwrite=overwrite, libver=SWMR_LIBVER) as st:
        yield st


def is_swmr_format(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an HDF5 file with a version 3 superblock (the format SWMR needs).

    The superblock version is fixed when a file is created: a store written in
    the default (HDF5 1.8) format cannot become SWMR-capable in place.
    """
    with open(path, "rb") as fh:
        head = fh.read(9)
    return len(head) == 9 and head[:8] == SIGNATURE and head[8] >= 3


def write_dataset(
    path: str | os.PathLike,
    group: str,
    ds: Any,
    *,
    if_exists: str = "fail",
    chunks: Mapping[str, int] | None = None,
) -> str:
    """Write ``ds`` as ``group`` of a new or existing SWMR store (``if_exists`` as in
    :func:`cgstore.formats.store.write_dataset`), atomically.

    ``"replace_group"`` (the CLI's ``--force``) keeps every other group of the
    store. An existing SWMR-format store (:func:`is_swmr_format`) is updated
    on a copy: other groups are copied byte for byte and a SWMR writer never
    touches them. A store in the default format can hold no SWMR dataset
    (its superblock cannot change): it is recreated when ``group`` is all it
    holds, and refused with a :class:`StoreError` naming its other groups
    otherwise, instead of deleting them.

    Returns
    -------
    str
        The group written (``"/particles/x"`` form).
    """
    path = Path(path)
    foreign = store.check_if_exists(path, if_exists)
    group = "/" + group.strip("/")
    replace = if_exists != "fail"
    if if_exists == "replace_file" or not path.exists() or foreign:
        ctx = create(path, overwrite=path.exists())
    else:
        found = [d.group for d in store.list_datasets(path)]
        if group in found and not replace:
            raise StoreError(
                f"{where(path, group)}: group already exists; pass --force to "
                "replace it (other groups are kept)"
            )
        others = [g for g in found if g != group]
        if is_swmr_format(path):
            ctx = store.update(path, libver=SWMR_LIBVER)
        elif not others and replace:
            ctx = create(path, overwrite=True)
        else:
            kept = f"its groups {', '.join(others)}" if others else "it"
            raise StoreError(
                f"{path}: not in the HDF5 1.10 (SWMR) file format, so a SWMR dataset cannot "
                f"be added and keep {kept}; write the SWMR run to a new file"
            )
    with ctx as st:
        st.write_dataset(group, ds, chunks=chunks, replace=replace)
    return group


def is_lock_error(exc: BaseException) -> bool:
    """Whether ``exc`` says another process holds the HDF5 file lock."""
    text = str(exc).lower()
    return "lock" in text or "resource temporarily unavailable" in text


def when_unlocked(fn: Callable[[], Any], timeout_s: float = 60.0) -> Any:
    """``fn()``, retried while another process holds the HDF5 file lock."""
    deadline = _time.monotonic() + timeout_s
    while True:
        try:
            return fn()
        except (StoreError, OSError) as exc:
            if not is_lock_error(exc) or _time.monotonic() > deadline:
                raise
            _time.sleep(0.01)


class SwmrAppender:
    """The single writer of a SWMR store: open once, append along ``dim``, close.

    Parameters
    ----------
    path
        Store created by :func:`create`.
    group
        Dataset group to append to.
    dim
        Unlimited dimension to append along.
    clock
        Variable written last for each index (readers take the count from it
        first, so they see whole indices only).
    """

    def __init__(self, path: Path, group: str, *, dim: str = "frame", clock: str = "time"):
        import h5py

        self.path, self.group, self.dim, self.clock = Path(path), group, dim, clock
        clear_status_flags(self.path)
        # SWMR readers lock the file while it is not (yet) in SWMR-write mode
        self._f = when_unlocked(lambda: h5py.File(self.path, "r+", libver=SWMR_LIBVER))
        self._g = self._f[group]
        self._vars = stream_variables(self._g, dim)
        self._f.swmr_mode = True

    def append(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Append index 0 of every ``arrays[name]`` (all variables along ``dim``)."""
        g = self._g
        missing = sorted(set(self._vars) - set(arrays))
        if missing:
            raise StoreError(
                f"{where(self.path, self.group)}: {self.dim} lacks {', '.join(missing)}"
            )
        n = g[self.clock].shape[0]
        for name in self._vars:
            if name != self.clock:
                d = g[name]
                d.resize(n + 1, axis=0)
                d[n] = arrays[name][0]
        self._f.flush()
        if self.dim in g:
            g[self.dim].resize((n + 1,))
        g[self.clock].resize((n + 1,))
        g[self.clock][n] = arrays[self.clock][0]
        self._f.flush()

    def flush(self) -> None:
        """Make everything written so far visible to SWMR readers."""
        self._f.flush()

    def close(self) -> None:
        """Close the file (SWMR write mode ends, its superblock flags are cleared)."""
        self._f.close()


def open_prefix(
    path: str | os.PathLike,
    group: str | None = None,
    *,
    dim: str = "frame",
    clock: str = "time",
    committed: Callable[[Any], int] | None = None,
    skip: Callable[[str], bool] | None = None,
    timeout_s: float = 10.0,
) -> xr.Dataset:
    """The whole-index prefix (loaded ``xarray.Dataset``) of a store a SWMR writer appends to.

    Parameters
    ----------
    path, group
        Store and dataset group (default: the store's only dataset).
    dim, clock
        Streamed dimension and the variable the writer writes last.
    committed
        ``committed(h5py_group) -> int``: the number of complete indices
        (default: the length of ``clock``).
    skip
        Variable names to leave out (e.g. records rewritten in place).
    timeout_s
        Retry a read caught mid-append for this long.
    """
    import h5netcdf
    import xarray as xr

    path = Path(path)
    deadline = _time.monotonic() + timeout_s
    while True:
        try:
            with h5netcdf.File(path, "r", libver=SWMR_LIBVER, swmr=True) as f:
                g = f[group] if group else f[_only_group(f)]
                h5 = g._h5group
                if committed is None:
                    h5[clock].refresh()
                    n = int(h5[clock].shape[0])
                else:
                    n = int(committed(h5))
                data = {}
                for name, var in g.variables.items():
                    if skip is not None and skip(name):
                        continue
                    # SWMR readers see a dataset's new extent and chunks only after refresh
                    dset = h5[name]
                    dset.refresh()
                    if var.dimensions and var.dimensions[0] == dim:
                        if dset.shape[0] < n:
                            raise OSError(f"{name} has {dset.shape[0]} < {n} {dim}s")
                        values = dset[:n]
                    else:
                        values = dset[...]
                    data[name] = (var.dimensions, np.asarray(values), dict(var.attrs))
                return xr.Dataset(data, attrs=dict(g.attrs))
        except (OSError, KeyError, ValueError, StoreError):
            if _time.monotonic() > deadline:
                raise
            _time.sleep(0.02)


def _only_group(f: Any) -> str:
    found = []

    def visit(g: Any) -> None:
        if store.KIND_ATTR in g.attrs:
            found.append(g.name)
        for sub in g.groups.values():
            visit(sub)

    visit(f)
    if len(found) != 1:
        raise KeyError(f"name the group: {len(found)} datasets in the store")
    return found[0]


# --------------------------------------------------------------------------- h5clear -s


def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & 0xFFFFFFFF


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle``, HDF5's metadata checksum.

    Examples
    --------
    >>> hex(lookup3(b"Four score and seven years ago"))  # Jenkins' own test vector
    '0x17770551'
    """
    M = 0xFFFFFFFF
    length = len(data)
    a = b = c = (0xDEADBEEF + length + initval) & M
    k = 0
    while length - k > 12:
        a = (a + struct.unpack_from("<I", data, k)[0]) & M
        b = (b + struct.unpack_from("<I", data, k + 4)[0]) & M
        c = (c + struct.unpack_from("<I", data, k + 8)[0]) & M
        a = (a - c) & M
        a ^= _rot(c, 4)
        c = (c + b) & M
        b = (b - a) & M
        b ^= _rot(a, 6)
        a = (a + c) & M
        c = (c - b) & M
        c ^= _rot(b, 8)
        b = (b + a) & M
        a = (a - c) & M
        a ^= _rot(c, 16)
        c = (c + b) & M
        b = (b - a) & M
        b ^= _rot(a, 19)
        a = (a + c) & M
        c = (c - b) & M
        c ^= _rot(b, 4)
        b = (b + a) & M
        k += 12
    rest = data[k:]
    if not rest:
        return c
    tail = rest + b"\0" * (12 - len(rest))
    a = (a + struct.unpack_from("<I", tail, 0)[0]) & M
    b = (b + struct.unpack_from("<I", tail, 4)[0]) & M
    c = (c + struct.unpack_from("<I", tail, 8)[0]) & M
    c ^= b
    c = (c - _rot(b, 14)) & M
    a ^= c
    a = (a - _rot(c, 11)) & M
    b ^= a
    b = (b - _rot(a, 25)) & M
    c ^= b
    c = (c - _rot(b, 16)) & M
    a ^= c
    a = (a - _rot(c, 4)) & M
    b ^= a
    b = (b - _rot(a, 14)) & M
    c ^= b
    c = (c - _rot(b, 24)) & M
    return c


def clear_status_flags(path: str | os.PathLike) -> bool:
    """Reset the "open for (SWMR) write" flags a killed writer left (``h5clear -s``).

    Only a version 2/3 superblock at offset 0 whose stored checksum this
    function reproduces is touched; returns whether flags were cleared.
    """
    path = Path(path)
    with open(path, "r+b") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:8] != SIGNATURE or head[8] not in (2, 3):
            return False
        size_offsets = head[9]
        n = 12 + 4 * size_offsets
        fh.seek(0)
        block = fh.read(n + 4)
        stored = struct.unpack_from("<I", block, n)[0]
        if lookup3(block[:n]) != stored:
            raise StoreError(f"{path}: superblock checksum mismatch; not clearing its flags")
        if block[11] == 0:
            return False
        fixed = block[:11] + b"\0" + block[12:n]
        fh.seek(0)
        fh.write(fixed + struct.pack("<I", lookup3(fixed)))
        fh.flush()
        os.fsync(fh.fileno())
    return True

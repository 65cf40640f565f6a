"""HDF5 SWMR (single writer, multiple readers) for streamed runs, as an option.

The default run store is written with HDF5's earliest file format (superblock
0/2, readable by every netCDF-4 library since HDF5 1.8) and the writer opens
it only while it appends one frame, retrying on the file lock
(:mod:`sims.sph.run`). With ``swmr=True`` the store is created with
``libver="latest"`` (superblock 3, needs HDF5 >= 1.10 / netCDF-C built on it
to read), the writer keeps it open in SWMR mode for the whole run and any
number of readers open it at any time through :func:`open_swmr`, without
retries. What changes in the file:

- the checkpoint record (JSON) lives in a ``checkpoint_record(particle,
  space)`` uint8 variable (3 bytes a particle, zero padded; the schema's own
  dimensions, so the store still validates), since SWMR forbids modifying
  attributes; the ``checkpoint`` attribute is brought up to date when the
  writer closes;
- frame variables are chunked one frame per chunk;
- a frame is appended as: every frame variable except ``time`` resized and
  written, flush; then ``time`` (and the ``frame`` dimension), flush. A reader
  takes the frame count from ``time`` first and reads that prefix of the
  others, so it always sees whole frames;
- a killed SWMR writer leaves the superblock's "open for SWMR write" flags
  set: SWMR readers still open the file, plain readers refuse it until
  :func:`clear_status_flags` (what ``h5clear -s`` does; :func:`sims.sph.run.resume_run`
  calls it) resets them.
"""

from __future__ import annotations

import json
import os
import struct
import time as _time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from cgstore.formats import store
from cgstore.formats.errors import StoreError, where

SIGNATURE = b"\x89HDF\r\n\x1a\n"


def frame_variables(group: Any) -> list[str]:
    """Names of the h5py datasets of ``group`` whose first dimension is ``frame``."""
    out = []
    for name, dset in group.items():
        if not hasattr(dset, "dims") or name == "frame" or not dset.ndim:
            continue
        dims = dset.dims[0]
        if len(dims) and dims[0].name.rsplit("/", 1)[-1] == "frame":
            out.append(name)
    return sorted(out)


def create_store(path: Path, group: str, ds: Any, *, overwrite: bool) -> None:
    """Create the run store with the latest HDF5 format (SWMR-capable), atomically."""
    import h5netcdf

    ds = ds.copy()
    # a netCDF variable on the schema's dimensions, so every netCDF reader still opens it
    shape = (ds.sizes["particle"], ds.sizes["space"])
    ds["checkpoint_record"] = (("particle", "space"), np.zeros(shape, np.uint8))
    with store.atomic_file(path, overwrite=overwrite) as tmp:
        f = h5netcdf.File(tmp, "w", libver="latest")
        try:
            f.attrs[store.VERSION_ATTR] = store.STORE_VERSION
            f.attrs["Conventions"] = "CF-1.10"
            f.attrs["history"] = "written by cgstore (HDF5 SWMR run)"
            # one frame per chunk: an append writes new chunks and never rewrites
            # (and so relocates) a compressed chunk a reader may be reading
            store.StoreWriter(f, path, tmp).write_dataset(group, ds, chunks={"frame": 1})
        finally:
            f.close()
        with store.open_h5(tmp, "a") as h5:  # before the rename: no reader can hold it yet
            write_record(h5[group], h5[group].attrs["checkpoint"])


def is_lock_error(exc: BaseException) -> bool:
    """Whether ``exc`` says another process holds the HDF5 file lock."""
    text = str(exc).lower()
    return "lock" in text or "resource temporarily unavailable" in text


def when_unlocked(fn: Any, timeout_s: float = 60.0) -> Any:
    """``fn()``, retried while another process holds the HDF5 file lock."""
    deadline = _time.monotonic() + timeout_s
    while True:
        try:
            return fn()
        except (StoreError, OSError) as exc:
            if not is_lock_error(exc) or _time.monotonic() > deadline:
                raise
            _time.sleep(0.01)


def write_record(group: Any, text: str) -> None:
    dset = group["checkpoint_record"]
    # the CRC lets a reader refuse a record it caught half rewritten
    data = text.encode()
    data += b"\n%08x" % zlib.crc32(data)
    if len(data) >= dset.size:
        raise StoreError(
            f"{group.file.filename}:{group.name}: checkpoint record of {len(data)} bytes exceeds "
            f"the {dset.size} a SWMR run reserves (3 per particle); too few particles for "
            "its rigid bodies, run it without swmr"
        )
    buf = np.zeros(dset.size, np.uint8)
    buf[: len(data)] = np.frombuffer(data, np.uint8)
    dset[...] = buf.reshape(dset.shape)


def read_checkpoint(group: Any) -> dict:
    """The checkpoint record of a run group (the dataset of SWMR runs, else the attribute)."""
    if "checkpoint_record" in group:
        raw = np.asarray(group["checkpoint_record"][...], np.uint8).tobytes().rstrip(b"\0")
        text, _, crc = raw.rpartition(b"\n")
        if not crc or int(crc, 16) != zlib.crc32(text):
            raise StoreError(f"{group.file.filename}:{group.name}: torn checkpoint record")
        return json.loads(text.decode())
    return json.loads(group.attrs["checkpoint"])


def is_swmr_run(path: Path, group: str) -> bool:
    with store.open_h5(path) as f:
        return group in f and "checkpoint_record" in f[group]


class SwmrAppender:
    """The run's writer in SWMR mode: open once, append frames, write checkpoints."""

    def __init__(self, path: Path, group: str) -> None:
        import h5py

        self.path, self.group = Path(path), group
        clear_status_flags(self.path)
        # SWMR readers lock the file while it is not (yet) in SWMR-write mode
        self._f = when_unlocked(lambda: h5py.File(self.path, "r+", libver="latest"))
        self._g = self._f[group]
        self._vars = frame_variables(self._g)
        self._f.swmr_mode = True

    def append(self, arrays: dict[str, np.ndarray]) -> None:
        g = self._g
        missing = sorted(set(self._vars) - set(arrays))
        if missing:
            raise StoreError(f"{where(self.path, self.group)}: frame lacks {', '.join(missing)}")
        n = g["time"].shape[0]
        for name in self._vars:
            if name != "time":
                d = g[name]
                d.resize(n + 1, axis=0)
                d[n] = arrays[name][0]
        self._f.flush()
        if "frame" in g:
            g["frame"].resize((n + 1,))
        g["time"].resize((n + 1,))
        g["time"][n] = arrays["time"][0]
        self._f.flush()

    def write_checkpoint(self, slot_arrays: dict[str, np.ndarray], record: dict) -> None:
        g = self._g
        for name, arr in slot_arrays.items():
            g[f"checkpoint_{record['slot']}_{name}"][...] = arr
        self._f.flush()
        write_record(g, json.dumps(record))
        self._f.flush()

    def current(self) -> dict:
        return read_checkpoint(self._g)

    def close(self) -> None:
        record = read_checkpoint(self._g)
        self._f.close()

        def update_attribute() -> None:  # plain mode again, where attributes may change
            with store.open_h5(self.path, "a") as f:
                f[self.group].attrs["checkpoint"] = json.dumps(record)

        when_unlocked(update_attribute)


def open_swmr(path: str | os.PathLike, group: str | None = None, *, timeout_s: float = 10.0):
    """The frames stored so far of a run that may be appending in SWMR mode (loaded).

    The committed frame count comes from the checkpoint record, which the
    writer updates only after a frame's data are flushed, and frames are
    chunked one per chunk and never rewritten, so the result is always a
    whole-frame prefix of the run. The checkpoint slots (rewritten in place)
    are left out.
    """
    import h5netcdf
    import xarray as xr

    path = Path(path)
    deadline = _time.monotonic() + timeout_s
    while True:
        try:
            with h5netcdf.File(path, "r", libver="latest", swmr=True) as f:
                g = f[group] if group else f[_only_group(f)]
                h5 = g._h5group
                h5["checkpoint_record"].refresh()
                n = int(read_checkpoint(h5)["frame"]) + 1  # record first
                data = {}
                for name, var in g.variables.items():
                    if name.startswith("checkpoint_"):
                        continue
                    # SWMR readers see a dataset's new extent and chunks only after refresh
                    dset = h5[name]
                    dset.refresh()
                    if var.dimensions and var.dimensions[0] == "frame":
                        if dset.shape[0] < n:
                            raise OSError(f"{name} has {dset.shape[0]} < {n} frames")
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
        if "cgstore_kind" in g.attrs:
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

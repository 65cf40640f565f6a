"""SPH runs in HDF5 SWMR mode: the checkpoint record and the run's SWMR writer.

The generic machinery (SWMR format bounds, the appender, whole-frame prefix
reads, lock retries, ``h5clear -s``) lives in :mod:`cgstore.formats.swmr`;
this module adds what is particular to a resumable SPH run:

- the checkpoint record (JSON) lives in a ``checkpoint_record(particle,
  space)`` uint8 variable (3 bytes a particle, zero padded; the schema's own
  dimensions, so the store still validates), since SWMR forbids modifying
  attributes; the ``checkpoint`` attribute is brought up to date when the
  writer closes;
- the committed frame count a reader sees comes from that record, which the
  writer updates only after a frame's data are flushed;
- a killed SWMR writer leaves the superblock's "open for SWMR write" flags
  set: SWMR readers still open the file, plain readers refuse it until
  :func:`cgstore.formats.swmr.clear_status_flags` (what ``h5clear -s`` does;
  :func:`cgstore.sims.sph.run.resume_run` calls it) resets them.
"""

from __future__ import annotations

import json
import os
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from cgstore.formats import store
from cgstore.formats import swmr as _swmr
from cgstore.formats.errors import StoreError

# the generic parts, re-exported for the run module and older callers
clear_status_flags = _swmr.clear_status_flags
lookup3 = _swmr.lookup3
when_unlocked = _swmr.when_unlocked


def create_store(path: Path, group: str, ds: Any, *, overwrite: bool) -> None:
    """Write the run group in the SWMR format, with its checkpoint record, atomically.

    ``overwrite`` replaces ``group`` and keeps the store's other groups, or
    refuses with a :class:`StoreError` where the store's format cannot hold
    them beside a SWMR run (see :func:`cgstore.formats.swmr.write_dataset`).
    """
    ds = ds.copy()
    # a netCDF variable on the schema's dimensions, so every netCDF reader still opens it
    shape = (ds.sizes["particle"], ds.sizes["space"])
    ds["checkpoint_record"] = (("particle", "space"), record_array(ds.attrs["checkpoint"], shape))
    if_exists = "replace_group" if overwrite else "fail"
    _swmr.write_dataset(path, group, ds, if_exists=if_exists, chunks={"frame": 1})


def record_array(text: str, shape: tuple[int, int], where_: str = "") -> np.ndarray:
    """``text`` with its CRC as a zero-padded uint8 array of ``shape``."""
    # the CRC lets a reader refuse a record it caught half rewritten
    data = text.encode()
    data += b"\n%08x" % zlib.crc32(data)
    size = int(np.prod(shape))
    if len(data) >= size:
        raise StoreError(
            f"{where_ or 'run store'}: checkpoint record of {len(data)} bytes exceeds "
            f"the {size} a SWMR run reserves (3 per particle); too few particles for "
            "its rigid bodies, run it without --swmr"
        )
    buf = np.zeros(size, np.uint8)
    buf[: len(data)] = np.frombuffer(data, np.uint8)
    return buf.reshape(shape)


def write_record(group: Any, text: str) -> None:
    """Rewrite the checkpoint record of an open h5py run group."""
    dset = group["checkpoint_record"]
    dset[...] = record_array(text, dset.shape, f"{group.file.filename}:{group.name}")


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


class SwmrAppender(_swmr.SwmrAppender):
    """The run's writer in SWMR mode: appends frames and writes checkpoints."""

    def write_checkpoint(self, slot_arrays: dict[str, np.ndarray], record: dict) -> None:
        g = self._g
        for name, arr in slot_arrays.items():
            g[f"checkpoint_{record['slot']}_{name}"][...] = arr
        self.flush()
        write_record(g, json.dumps(record))
        self.flush()

    def current(self) -> dict:
        return read_checkpoint(self._g)

    def close(self) -> None:
        record = read_checkpoint(self._g)
        super().close()

        def update_attribute() -> None:  # plain mode again, where attributes may change
            with store.open_h5(self.path, "a") as f:
                f[self.group].attrs["checkpoint"] = json.dumps(record)

        when_unlocked(update_attribute)


def _committed_frames(h5group: Any) -> int:
    h5group["checkpoint_record"].refresh()
    return int(read_checkpoint(h5group)["frame"]) + 1


def open_swmr(path: str | os.PathLike, group: str | None = None, *, timeout_s: float = 10.0):
    """The frames stored so far of a run that may be appending in SWMR mode (loaded).

    The committed frame count comes from the checkpoint record, and frames are
    chunked one per chunk and never rewritten, so the result is always a
    whole-frame prefix of the run. The checkpoint slots (rewritten in place)
    are left out.
    """
    return _swmr.open_prefix(
        path,
        group,
        committed=_committed_frames,
        skip=lambda name: name.startswith("checkpoint_"),
        timeout_s=timeout_s,
    )

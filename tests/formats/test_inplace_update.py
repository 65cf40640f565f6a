"""In-place updates cost O(the dataset); which layout or situation falls back to a copy; repack.

The references are independent of the writer: bytes counted at the file object
HDF5 writes through, the file's inode (an update on a copy renames a new file
into place, an in-place one keeps it), h5py snapshots of every other group
(arrays, attributes, stored chunk bytes) and netCDF-C (``ncdump``) on the result.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from cgstore.formats import inplace, journal, store
from cgstore.formats.errors import StoreError
from cgstore.formats.samples import sample_btf
from store_snapshot import snapshot, without


def _big(seed: int, n_dirs: int = 8, size: int = 64):
    return sample_btf(n_dirs=n_dirs, size=size, seed=seed)


@pytest.fixture()
def store_path(tmp_path):
    path = tmp_path / "s.h5"
    store.write_datasets(path, {"btf/big": _big(1), "btf/keep": _big(2, 4, 16)}, compression="none")
    return path


def _counting(monkeypatch):
    """Count the bytes HDF5 writes to the store (and the journal's size at the commit)."""
    seen = {"written": 0, "journal": 0}

    class Counting(journal.JournaledFile):
        def write(self, data):
            seen["written"] += len(data)
            return super().write(data)

        def commit(self):
            seen["journal"] = self._journal.tell()
            super().commit()

    monkeypatch.setattr(store, "_journaled_file", Counting)
    return seen


def test_adding_a_dataset_writes_about_that_dataset(store_path, monkeypatch):
    seen = _counting(monkeypatch)
    small = _big(3, 4, 16)
    inode = store_path.stat().st_ino
    before = snapshot(store_path)
    store.write_dataset(store_path, "btf/small", small, compression="none")
    assert store_path.stat().st_ino == inode  # in place, no copy renamed over it
    nbytes = sum(int(v.nbytes) for v in small.variables.values())
    big = os.path.getsize(store_path)
    assert nbytes < seen["written"] < nbytes + 64 * 1024 < big / 4
    assert seen["journal"] < 16 * 1024  # only metadata of the old file was overwritten
    assert without(snapshot(store_path), ["/btf/small"]) == before
    with store.open_dataset(store_path, "btf/small") as back:
        np.testing.assert_array_equal(back.reflectance.values, small.reflectance.values)
    assert not journal.journal_path(store_path).exists()


def test_a_swmr_format_store_is_updated_on_a_copy(tmp_path):
    from cgstore.formats import swmr

    path = tmp_path / "swmr.h5"
    with swmr.create(path) as st:
        st.write_dataset("btf/a", _big(1, 4, 16))
    assert inplace.superblock_version(path) == 3
    inode = path.stat().st_ino
    store.write_dataset(path, "btf/b", _big(2, 4, 16))
    assert path.stat().st_ino != inode  # a copy renamed into place
    assert [d.group for d in store.list_datasets(path)] == ["/btf/a", "/btf/b"]


_READER = r"""
import sys, time, h5py
from pathlib import Path
with h5py.File(sys.argv[1], "r") as f:
    Path(sys.argv[2]).touch()
    while not Path(sys.argv[3]).exists():
        time.sleep(0.01)
    print(sorted(f["btf"]))
"""


def _wait(path, proc):
    while not path.exists():
        assert proc.poll() is None, "the helper process ended early"
        time.sleep(0.01)


def test_a_reader_holding_the_store_makes_the_update_work_on_a_copy(store_path, tmp_path):
    ready, done = tmp_path / "ready", tmp_path / "done"
    proc = subprocess.Popen(
        [sys.executable, "-c", _READER, str(store_path), str(ready), str(done)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        _wait(ready, proc)
        inode = store_path.stat().st_ino
        store.write_dataset(store_path, "btf/new", _big(3, 4, 16))
        assert store_path.stat().st_ino != inode
    finally:
        done.touch()
        out, _ = proc.communicate(timeout=60)
    assert out.strip() == "['big', 'keep']"  # the reader kept reading the old file
    assert [d.group for d in store.list_datasets(store_path)][-1] == "/btf/new"


_WRITER = r"""
import sys, time
from pathlib import Path
from cgstore.formats.journal import JournaledFile
fh = JournaledFile(sys.argv[1])
Path(sys.argv[2]).touch()
while not Path(sys.argv[3]).exists():
    time.sleep(0.01)
fh.commit()
"""


def test_an_update_while_another_writer_holds_the_store_is_refused(store_path, tmp_path):
    ready, done = tmp_path / "ready", tmp_path / "done"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(store_path), str(ready), str(done)])
    try:
        _wait(ready, proc)
        before = store_path.read_bytes()
        with pytest.raises(StoreError, match=r"s\.h5: is locked by another"):
            store.write_dataset(store_path, "btf/new", _big(3, 4, 16))
        assert store_path.read_bytes() == before
    finally:
        done.touch()
        proc.wait(60)
    assert not journal.journal_path(store_path).exists()


def test_replacing_in_place_leaves_waste_and_repack_returns_it(store_path):
    for seed in (10, 11):
        store.write_dataset(
            store_path, "btf/big", _big(seed), if_exists="replace_group", compression="none"
        )
    report = inplace.storage_report(store_path)
    data_one = sum(int(v.nbytes) for v in _big(10).variables.values())
    assert report.wasted_bytes > 1.5 * data_one  # two old copies of btf/big
    before = snapshot(store_path)
    was, now = store.repack(store_path)
    assert was == report and now.file_bytes < report.file_bytes - 1.5 * data_one
    assert now.wasted_fraction < 0.05
    assert snapshot(store_path) == before  # every array, attribute, chunk and scale
    if shutil.which("ncdump"):
        subprocess.run(["ncdump", "-h", str(store_path)], check=True, capture_output=True)
    with store.open_dataset(store_path, "btf/big") as back:
        np.testing.assert_array_equal(back.reflectance.values, _big(11).reflectance.values)


def test_an_update_repacks_once_half_the_file_is_waste(store_path, monkeypatch):
    monkeypatch.setattr(inplace, "REPACK_MIN_WASTE_BYTES", 0)
    sizes, waste = [], []
    for seed in (20, 21, 22):
        waste.append(inplace.storage_report(store_path).wasted_fraction)
        store.write_dataset(
            store_path, "btf/big", _big(seed), if_exists="replace_group", compression="none"
        )
        sizes.append(os.path.getsize(store_path))
    # in place while at most half the file is waste, then one compact copy
    assert waste[0] < waste[1] <= inplace.REPACK_WASTE_FRACTION < waste[2]
    assert sizes[0] < sizes[1] and sizes[2] < sizes[0]
    assert inplace.storage_report(store_path).wasted_fraction < inplace.REPACK_WASTE_FRACTION
    assert [d.group for d in store.list_datasets(store_path)] == ["/btf/big", "/btf/keep"]


def test_a_journal_of_a_replaced_file_is_dropped_not_applied(store_path, tmp_path):
    fh = journal.JournaledFile(store_path)
    fh.write(b"x")  # an update of the old file, killed (its journal stays)
    fh.close()
    store.write_datasets(store_path, {"btf/fresh": _big(5, 4, 16)}, if_exists="replace_file")
    fresh = store_path.read_bytes()
    assert journal.journal_path(store_path).exists()
    assert [d.group for d in store.list_datasets(store_path)] == ["/btf/fresh"]
    assert store_path.read_bytes() == fresh and not journal.journal_path(store_path).exists()


_KILLED_WRITER = r"""
import os, signal, sys
from cgstore.formats.journal import JournaledFile
fh = JournaledFile(sys.argv[1])
fh.seek(0)
fh.write(b"\0" * 64)  # the superblock overwritten ...
fh.seek(0, 2)
fh.write(b"tail" * 100)  # ... the file grown, and the writer dies
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_update_journal_is_rolled_back_by_a_reader(store_path):
    import fcntl

    before = store_path.read_bytes()
    proc = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(store_path)], timeout=60)
    assert proc.returncode == -9
    assert store_path.read_bytes()[:64] == bytes(64) and journal.journal_path(store_path).exists()
    with open(store_path, "rb") as held:  # another process holding the file: no roll-back yet
        fcntl.flock(held, fcntl.LOCK_SH)
        with pytest.raises(StoreError, match="rolled back when no other process holds"):
            journal.recover(store_path, wait_s=0.1)
    assert [d.group for d in store.list_datasets(store_path)] == ["/btf/big", "/btf/keep"]
    assert store_path.read_bytes() == before
    assert journal.recover(store_path) is False

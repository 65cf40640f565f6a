"""A killed convert loses nothing and its leftovers go on the next write (issue 13)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from cgstore.formats import store

# A real `convert` whose copy stops after its first block: it says so through a file
# and waits there to be killed (no timing involved).
_STUCK_CONVERT = r"""
import sys, time
from pathlib import Path
from cgstore.formats import convert, store
real = store._write_array
def first_block_then_wait(target, data, chunks, progress, source=("?", "?")):
    real(target, data[tuple(slice(0, c) for c in chunks)], chunks, progress, source)
    getattr(target, "_h5ds", target).file.flush()  # the block (and metadata) reach the file
    Path(sys.argv[3]).touch()
    while True:
        time.sleep(1)
store._write_array = first_block_then_wait
convert.convert(sys.argv[1], sys.argv[2], overwrite=True)
"""


def _temps(folder):
    return sorted(p for p in folder.iterdir() if p.name.endswith(".tmp"))


def _wait_for(path, proc):
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"the convert ended ({proc.returncode}) before it could be killed")
        time.sleep(0.01)


def _stuck_convert(source, target, ready):
    return subprocess.Popen(
        [sys.executable, "-c", _STUCK_CONVERT, str(source), str(target), str(ready)]
    )


def test_kill_9_mid_convert_keeps_the_old_file_and_the_next_write_cleans_up(
    tmp_path, sample_datasets
):
    """Into a new file: the killed convert's temporary file goes on the next write."""
    from cgstore.formats.samples import sample_btf

    sample_store = tmp_path / "source.h5"
    store.write_datasets(sample_store, {"btf/s": sample_btf(n_dirs=4, size=16)})
    target = tmp_path / "target.h5"
    ready = tmp_path / "ready"
    proc = _stuck_convert(sample_store, target, ready)
    try:
        _wait_for(ready, proc)
        (leftover,) = _temps(tmp_path)
        assert leftover.name.startswith(f".target.h5.{proc.pid}-")
        assert leftover.stat().st_size > 0  # the first block is in it
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(60)
    assert not target.exists()  # nothing published
    assert _temps(tmp_path) == [leftover]  # ... and the killed writer's leftover

    unrelated = tmp_path / ".other.h5.12345-0123abcd.tmp"
    unrelated.write_bytes(b"x")
    store.write_datasets(
        target, {"btf/new": sample_datasets["btf/sample"]}, if_exists="replace_file"
    )
    assert _temps(tmp_path) == [unrelated]  # only the target's stale file went
    assert [d.group for d in store.list_datasets(target)] == ["/btf/new"]


def test_kill_9_mid_convert_into_a_store_is_rolled_back_by_the_next_reader(
    tmp_path, sample_datasets
):
    """Into an existing store (in place, journaled): the next reader restores the old file."""
    from cgstore.formats import journal
    from cgstore.formats.samples import sample_btf

    sample_store = tmp_path / "source.h5"
    store.write_datasets(sample_store, {"btf/s": sample_btf(n_dirs=4, size=16)})
    target = tmp_path / "target.h5"
    store.write_datasets(target, {"btf/old": sample_datasets["btf/sample"]})
    before = target.read_bytes()
    ready = tmp_path / "ready"
    proc = _stuck_convert(sample_store, target, ready)
    try:
        _wait_for(ready, proc)
        assert journal.journal_path(target).exists()
        assert target.stat().st_size > len(before)  # the first block is in the store
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(60)
    assert _temps(tmp_path) == []  # no copy of the store was made
    assert [d.group for d in store.list_datasets(target)] == ["/btf/old"]  # rolls back
    assert target.read_bytes() == before  # the old file, byte for byte
    assert not journal.journal_path(target).exists()


def test_a_live_writers_temporary_file_is_kept(tmp_path, sample_datasets):
    target = tmp_path / "t.h5"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        live = tmp_path / f".t.h5.{sleeper.pid}-89abcdef.tmp"
        live.write_bytes(b"in progress")
        dead_pid = _dead_pid()
        dead = tmp_path / f".t.h5.{dead_pid}-01234567.tmp"
        dead.write_bytes(b"left over")
        removed = store.remove_stale_temp_files(target)
        assert removed == [dead]
        assert live.exists() and not dead.exists()
    finally:
        sleeper.kill()
        sleeper.wait(30)


def test_legacy_temporary_files_go_only_when_old(tmp_path):
    target = tmp_path / "t.h5"
    fresh = tmp_path / ".t.h5.0123abcd.tmp"
    old = tmp_path / ".t.h5.89abcdef.tmp"
    for p in (fresh, old):
        p.write_bytes(b"x")
    past = time.time() - store.LEGACY_TEMP_MAX_AGE_S - 60
    os.utime(old, (past, past))
    assert store.remove_stale_temp_files(target) == [old]
    assert fresh.exists()


def test_the_directory_is_fsynced_after_the_rename(tmp_path, sample_datasets, monkeypatch):
    synced = []
    real = os.fsync

    def spy(fd):
        synced.append(os.path.realpath(f"/proc/self/fd/{fd}"))
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    target = tmp_path / "d.h5"
    store.write_datasets(target, {"btf/s": sample_datasets["btf/sample"]})
    assert synced[-1] == os.path.realpath(tmp_path)  # the last fsync: the directory entry


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait(30)
    pid = proc.pid
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid
    pytest.skip("the pid of an ended process was reused at once")

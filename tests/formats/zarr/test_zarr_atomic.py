"""Zarr writes publish atomically: kill -9 a convert at chosen points, the target stays whole."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import samples, store, zarr_store

#: Child: convert SOURCE to TARGET, stopping (marker file, then sleep) at a chosen point.
CHILD = r"""
import os, sys, time
from pathlib import Path
from cgstore.formats import convert, zarr_store

source, target, point, marker = sys.argv[1:5]
force = point.startswith("force-")

def stop():
    Path(marker).write_text(str(os.getpid()))
    time.sleep(600)

if point.endswith("after-group"):
    write_group = zarr_store.write_group
    def slow(root, group, ds, **kw):
        write_group(root, group, ds, **kw)
        stop()
    zarr_store.write_group = slow
elif point.endswith("between-renames"):
    rename, calls = os.rename, []
    def counted(a, b):
        calls.append(b)
        if len(calls) == 2:  # the old group moved aside, the new one not yet in place
            stop()
        rename(a, b)
    zarr_store.os.rename = counted
convert.convert(source, target, overwrite=force)
"""


def _tree(root: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file below ``root`` (hidden ones included)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _kill_at(tmp_path: Path, source: Path, target: Path, point: str) -> None:
    marker = tmp_path / f"{point}.stopped"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(source), str(target), point, str(marker)],
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    while not marker.exists():
        if child.poll() is not None:
            pytest.fail(f"the writer ended before {point}: {child.stderr.read().decode()}")
        if time.monotonic() > deadline:
            child.kill()
            pytest.fail(f"the writer never reached {point}")
        time.sleep(0.05)
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=30)
    child.stderr.close()


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("src") / "src.h5"
    ds = samples.sample_store_datasets()
    store.write_datasets(
        path, {k: ds[k] for k in ("gaze/synthetic_walk", "particles/falling_cube")}
    )
    return path


def test_a_killed_convert_leaves_no_target_and_the_next_writer_cleans_up(tmp_path, source):
    target = tmp_path / "new.zarr"
    _kill_at(tmp_path, source, target, "after-group")
    assert not target.exists()  # nothing published, nothing half-written under the name
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".new.zarr.")]
    assert len(leftovers) == 1  # the staging directory of the dead writer, hidden
    zarr_store.write_datasets(target, {"gaze/walk": samples.sample_gaze()})
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".new.zarr.")]
    assert [i.group for i in store.list_datasets(target)] == ["/gaze/walk"]


def test_a_killed_forced_convert_leaves_the_existing_store_byte_identical(tmp_path, source):
    target = tmp_path / "db.zarr"
    zarr_store.write_datasets(
        target,
        {
            "gaze/synthetic_walk": samples.sample_gaze(seed=1),
            "btf/keep": samples.sample_btf(size=8),
        },
    )
    before = _tree(target)
    _kill_at(tmp_path, source, target, "force-after-group")
    assert _tree(target) == before
    with xr.open_dataset(target, group="gaze/synthetic_walk", engine="cgstore") as ds:
        ref = samples.sample_gaze(seed=1)
        np.testing.assert_array_equal(ds.head_pitch.values, ref.head_pitch.values)


def test_a_kill_between_the_renames_of_a_replaced_group_is_undone(tmp_path, source):
    target = tmp_path / "db.zarr"
    old = samples.sample_gaze(seed=1)
    zarr_store.write_datasets(
        target, {"gaze/synthetic_walk": old, "btf/keep": samples.sample_btf(size=8)}
    )
    before = _tree(target)
    _kill_at(tmp_path, source, target, "force-between-renames")
    assert not (target / "gaze" / "synthetic_walk").exists()  # moved aside when killed
    zarr_store.recover_local(target)  # what the next writer does first
    assert _tree(target) == before


def test_force_replaces_the_groups_written_and_keeps_the_others(tmp_path, source):
    from cgstore.formats import convert

    target = tmp_path / "db.zarr"
    zarr_store.write_datasets(
        target,
        {
            "gaze/synthetic_walk": samples.sample_gaze(seed=1),
            "btf/keep": samples.sample_btf(size=8),
        },
    )
    with pytest.raises(store.StoreError, match="already exists; pass --force"):
        convert.convert(source, target)
    with pytest.raises(store.StoreError, match=r"/gaze/synthetic_walk: the store already holds"):
        store.write_dataset(target, "gaze/synthetic_walk", samples.sample_gaze())
    convert.convert(source, target, overwrite=True)
    groups = [i.group for i in store.list_datasets(target)]
    assert groups == ["/btf/keep", "/gaze/synthetic_walk", "/particles/falling_cube"]
    with xr.open_dataset(target, group="gaze/synthetic_walk", engine="cgstore") as ds:
        np.testing.assert_array_equal(
            ds.head_pitch.values, samples.sample_gaze(seed=0).head_pitch.values
        )
    # the root zarr.json (consolidated metadata) lists the new group: plain xarray sees it
    tree = xr.open_datatree(target, engine="zarr")
    assert "falling_cube" in tree["particles"].children
    store.write_dataset(target, "btf/keep", samples.sample_btf(size=4), if_exists="replace_file")
    assert [i.group for i in store.list_datasets(target)] == ["/btf/keep"]

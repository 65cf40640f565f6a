"""A write that fails half way (exception or kill) leaves the previous file byte-identical."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import dask.array as da
import numpy as np
import pytest
from cgstore.formats import store


def _failing_copy(ds, after_blocks: int = 3):
    """``ds`` whose reflectance raises after some blocks have been written."""
    calls = {"n": 0}

    def block(x):
        calls["n"] += 1
        if calls["n"] > after_blocks:
            raise RuntimeError("disk on fire")
        return x

    arr = da.from_array(ds.reflectance.values, chunks=(1, 1, 3, 32, 32))
    bad = ds.copy()
    bad["reflectance"] = ds.reflectance.copy(data=arr.map_blocks(block, dtype=arr.dtype))
    return bad


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_failed_update_leaves_old_file_identical(sample_store, sample_datasets):
    before = sample_store.read_bytes()
    with pytest.raises(RuntimeError, match="disk on fire"):
        with store.update(sample_store) as st:
            st.write_dataset("btf/new", _failing_copy(sample_datasets["btf/sample"]))
    assert sample_store.read_bytes() == before
    assert _leftovers(sample_store.parent) == []


def test_failed_overwrite_leaves_old_file_identical(sample_store, sample_datasets):
    before = sample_store.read_bytes()
    with pytest.raises(RuntimeError, match="disk on fire"):
        store.write_datasets(
            sample_store,
            {"btf/x": _failing_copy(sample_datasets["btf/sample"])},
            if_exists="replace_file",
        )
    assert sample_store.read_bytes() == before
    assert _leftovers(sample_store.parent) == []


def test_exception_in_user_block_leaves_no_file(tmp_path, sample_datasets):
    target = tmp_path / "new.h5"
    with pytest.raises(KeyError):
        with store.create(target) as st:
            st.write_dataset("btf/a", sample_datasets["btf/sample"])
            raise KeyError("user code failed")
    assert not target.exists()
    assert _leftovers(tmp_path) == []


def test_update_adds_and_replaces_groups(sample_store, sample_datasets):
    with store.update(sample_store) as st:
        st.write_dataset("btf/copy", sample_datasets["btf/sample"])
        st.write_dataset(
            "btf/sample", sample_datasets["btf/sample"].isel(y=slice(0, 4)), replace=True
        )
    groups = {d.group for d in store.list_datasets(sample_store)}
    assert {"/btf/copy", "/btf/sample", "/gaze/synthetic_walk"} <= groups
    with store.open_dataset(sample_store, "btf/sample") as ds:
        assert ds.sizes["y"] == 4
    with pytest.raises(Exception, match="group already exists; pass --force"):
        with store.update(sample_store) as st:
            st.write_dataset("btf/copy", sample_datasets["btf/sample"])


SLOW_WRITER = r"""
import sys, time
import dask.array as da
from cgstore.formats import store
from cgstore.formats.samples import sample_btf
ds = sample_btf()
def slow(x):
    time.sleep(0.2)
    return x
arr = da.from_array(ds.reflectance.values, chunks=(1, 1, 3, 32, 32)).map_blocks(slow)
ds["reflectance"] = ds.reflectance.copy(data=arr)
print("start", flush=True)
store.write_datasets(sys.argv[1], {"btf/slow": ds}, if_exists="replace_file")
"""


def test_killed_writer_leaves_old_file_identical(sample_store):
    before = sample_store.read_bytes()
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITER, str(sample_store)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "start"
    deadline = time.monotonic() + 60
    while not _leftovers(sample_store.parent) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _leftovers(sample_store.parent), "the writer never created its temporary file"
    time.sleep(0.5)  # some blocks are in the temporary file now
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert sample_store.read_bytes() == before
    groups = [d.group for d in store.list_datasets(sample_store)]
    assert "/btf/slow" not in groups


def test_append_frames_in_place(sample_store, sample_datasets):
    ds = sample_datasets["particles/falling_cube"]
    frame = {
        k: ds[k].values[-1:]
        for k in ("time", "position", "velocity", "temperature", "density", "phase")
    }
    frame["time"] = frame["time"] + 1.0
    with store.append(sample_store) as st:
        n = st.append("particles/falling_cube", "frame", frame)
    assert n == ds.sizes["frame"] + 1
    with store.open_dataset(sample_store, "particles/falling_cube") as back:
        assert back.sizes["frame"] == n
        np.testing.assert_array_equal(back.position.values[-1], ds.position.values[-1])
        assert back.time.values[-1] == pytest.approx(ds.time.values[-1] + 1.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: f.pop("density"), r"append along 'frame' needs values for density"),
        (
            lambda f: f.update(position=np.zeros((1, 5, 3))),
            r"variable 'position': appended block has shape \(1, 5, 3\)",
        ),
        (lambda f: f.update(mass=np.zeros(3)), r"cannot append mass along 'frame'"),
        (lambda f: f.update(time=np.zeros(2)), r"disagree on the length along 'frame'"),
    ],
)
def test_append_rejects_inconsistent_blocks(sample_store, sample_datasets, change, message):
    from cgstore.formats.errors import SchemaError

    ds = sample_datasets["particles/falling_cube"]
    frame = {
        k: ds[k].values[-1:]
        for k in ("time", "position", "velocity", "temperature", "density", "phase")
    }
    change(frame)
    with pytest.raises(SchemaError, match=message):
        with store.append(sample_store) as st:
            st.append("particles/falling_cube", "frame", frame)


def test_truncate_drops_trailing_frames_of_every_frame_variable(sample_store, sample_datasets):
    from cgstore.formats.errors import SchemaError

    ds = sample_datasets["particles/falling_cube"]
    n = ds.sizes["frame"]
    assert n >= 2
    with store.append(sample_store) as st:
        assert st.truncate("particles/falling_cube", "frame", n - 1) == n - 1
        with pytest.raises(SchemaError, match=r"cannot truncate 'frame' of length \d+ to \d+"):
            st.truncate("particles/falling_cube", "frame", n + 5)
        with pytest.raises(SchemaError, match="'particle' is not an unlimited dimension"):
            st.truncate("particles/falling_cube", "particle", 1)
    with store.open_dataset(sample_store, "particles/falling_cube") as back:
        assert back.sizes["frame"] == n - 1
        np.testing.assert_array_equal(back.position.values, ds.position.values[: n - 1])
        np.testing.assert_array_equal(back.time.values, ds.time.values[: n - 1])


def test_create_with_the_latest_file_format(tmp_path, sample_datasets):
    import h5py

    ds = sample_datasets["particles/falling_cube"]
    paths = {}
    for libver in (None, "latest"):
        paths[libver] = tmp_path / f"{libver}.h5"
        with store.create(paths[libver], libver=libver) as st:
            st.write_dataset("particles/falling_cube", ds)
    # byte 8 of an HDF5 file is its superblock version: 3 (what SWMR needs) only on request
    assert paths["latest"].read_bytes()[8] == 3
    assert paths[None].read_bytes()[8] in (0, 2)
    path = paths["latest"]
    with h5py.File(path) as f:
        assert f.attrs["history"] == "written by cgstore"
    with store.open_h5(path, swmr=True) as f:
        assert "particles/falling_cube/position" in f

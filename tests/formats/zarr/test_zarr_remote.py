"""Zarr stores on a real S3-compatible server (moto, 127.0.0.1) and on a plain HTTP server."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import convert, inspect, samples, store
from cgstore.formats.errors import StoreError
from cgstore.formats.storage import StoreURL


@pytest.fixture(scope="module")
def h5_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("remote") / "s.h5"
    ds = samples.sample_store_datasets()
    keep = ("gaze/synthetic_walk", "particles/falling_cube")
    store.write_datasets(path, {k: ds[k] for k in keep})
    return path


def test_convert_to_s3_open_by_url_and_back(s3, h5_store, tmp_path):
    url = s3.url("db.zarr")
    convert.convert(h5_store, url)
    keys = s3.filesystem().find(f"{s3.bucket}")
    assert f"{s3.bucket}/db.zarr/zarr.json" in keys
    assert not [k for k in keys if "/." in k], "a staging prefix was left behind"
    plain, options = str(url), url.storage_options  # a plain string URL + storage_options
    for group in ("gaze/synthetic_walk", "particles/falling_cube"):
        with (
            xr.open_dataset(plain, group=group, engine="cgstore", storage_options=options) as a,
            xr.open_dataset(h5_store, group=group, engine="cgstore") as b,
        ):
            xr.testing.assert_identical(a.load(), b.load())
    report = inspect.validate_store(url)
    assert [g["path"] for g in report["groups"]] == [i.group for i in store.list_datasets(url)]
    back = tmp_path / "back.h5"
    convert.convert(url, back)
    with xr.open_dataset(back, group="gaze/synthetic_walk", engine="cgstore") as a:
        with xr.open_dataset(h5_store, group="gaze/synthetic_walk", engine="cgstore") as b:
            xr.testing.assert_identical(a.load(), b.load())
    # plain xarray + zarr read the store on the object store, without cgstore
    ds = xr.open_zarr(plain, group="particles/falling_cube", storage_options=options)
    np.testing.assert_array_equal(
        ds.position.values, store.open_dataset(h5_store, "particles/falling_cube").position.values
    )


def test_hdf5_is_not_written_to_a_url(s3, h5_store):
    from cgstore.formats.errors import ParameterError

    with pytest.raises(ParameterError, match="writes to URLs in Zarr only"):
        convert.convert(h5_store, s3.url("db.h5"))


def test_force_on_s3_replaces_one_group_and_keeps_the_others(s3, h5_store):
    url = s3.url()
    store.write_datasets(
        url,
        {
            "gaze/synthetic_walk": samples.sample_gaze(seed=1),
            "btf/keep": samples.sample_btf(size=8),
        },
    )
    with pytest.raises(StoreError, match="already exists; pass --force"):
        convert.convert(h5_store, url)
    convert.convert(h5_store, url, overwrite=True, groups=["gaze"])
    assert [i.group for i in store.list_datasets(url)] == ["/btf/keep", "/gaze/synthetic_walk"]
    with xr.open_dataset(url, group="gaze/synthetic_walk", engine="cgstore") as ds:
        np.testing.assert_array_equal(
            ds.head_pitch.values, samples.sample_gaze(seed=0).head_pitch.values
        )


CHILD = r"""
import json, os, sys, time
from pathlib import Path
from cgstore.formats import convert, zarr_store
from cgstore.formats.storage import StoreURL

source, url, options, marker = sys.argv[1:5]
write_group = zarr_store.write_group
def slow(root, group, ds, **kw):
    write_group(root, group, ds, **kw)
    Path(marker).write_text("stopped")
    time.sleep(600)
zarr_store.write_group = slow
convert.convert(source, StoreURL(url, json.loads(options)))
"""


def test_a_killed_convert_to_s3_leaves_nothing_under_the_target_prefix(s3, h5_store, tmp_path):
    url = s3.url("killed.zarr")
    marker = tmp_path / "stopped"
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            CHILD,
            str(h5_store),
            str(url),
            json.dumps(url.storage_options),
            str(marker),
        ]
    )
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert child.poll() is None, "the writer ended before the kill point"
        assert time.monotonic() < deadline, "the writer never reached the kill point"
        time.sleep(0.05)
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=30)
    fs = s3.filesystem()
    assert not fs.exists(f"{s3.bucket}/killed.zarr")
    staged = [k for k in fs.ls(s3.bucket) if k.split("/")[-1].startswith(".killed.zarr.")]
    assert staged, "the dead writer staged under a hidden prefix beside the target"
    with pytest.raises(StoreError, match="no such Zarr store"):
        store.list_datasets(url)


def test_wrong_credentials_are_refused_in_one_line(s3, h5_store):
    url = s3.url("creds.zarr")
    convert.convert(h5_store, url, groups=["gaze"])
    bad = StoreURL(str(url), s3.options(key="AKIAEXPIREDKEY000000", secret="expired"))
    with pytest.raises(StoreError) as err:
        xr.open_dataset(bad, group="gaze/synthetic_walk", engine="cgstore")
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{url}: ") and "access denied" in text


def test_an_unreachable_endpoint_fails_fast_in_one_line(tmp_path):
    from object_servers import free_port

    port = free_port()  # nothing listens there: connection refused
    url = StoreURL(
        "s3://bucket/db.zarr",
        {"key": "k", "secret": "s", "client_kwargs": {"endpoint_url": f"http://127.0.0.1:{port}"}},
    )
    start = time.monotonic()
    with pytest.raises(StoreError) as err:
        xr.open_dataset(url, engine="cgstore")
    assert time.monotonic() - start < 60, "no hang on a closed port"
    text = str(err.value)
    assert "\n" not in text and "s3://bucket/db.zarr" in text and "unreachable" in text
    with pytest.raises(StoreError, match=r"http://127\.0\.0\.1:\d+/db\.zarr: .*unreachable"):
        xr.open_dataset(f"http://127.0.0.1:{port}/db.zarr", engine="cgstore")


def test_a_zarr_store_on_a_plain_http_server_opens_read_only(http_root, h5_store):
    folder, base, _ = http_root
    convert.convert(h5_store, folder / "db.zarr")
    url = f"{base}/db.zarr"
    assert [i.group for i in store.list_datasets(url)] == [
        i.group for i in store.list_datasets(h5_store)
    ]
    with xr.open_dataset(url, group="particles/falling_cube", engine="cgstore") as a:
        with xr.open_dataset(h5_store, group="particles/falling_cube", engine="cgstore") as b:
            xr.testing.assert_identical(a.load(), b.load())
    tree = xr.open_datatree(url, engine="cgstore")
    assert tree["gaze/synthetic_walk"].attrs["cgstore_kind"] == "gaze"

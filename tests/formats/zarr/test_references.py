"""Virtual Zarr references (kerchunk) to an HDF5 store published on an HTTP server."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import references, samples, store


@pytest.fixture(scope="module")
def h5_store(tmp_path_factory):
    pytest.importorskip("kerchunk")
    path = tmp_path_factory.mktemp("refs") / "db.h5"
    store.write_datasets(path, samples.sample_store_datasets())
    return path


def test_references_on_http_open_lazily_and_equal_the_file(h5_store, http_root, tmp_path, capsys):
    from cgstore.tools.cli import main

    folder, base, server = http_root
    shutil.copy(h5_store, folder / "db.h5")
    refs = tmp_path / "refs.json"
    assert main(["refs", "make", str(h5_store), str(refs), "--url", f"{base}/db.h5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["groups"] == [
        i.group for i in store.list_datasets(h5_store)
    ]
    assert main(["refs", "make", str(h5_store), str(refs)]) == 1  # exists, no --force
    size = (folder / "db.h5").stat().st_size
    with xr.open_dataset(refs, group="btf/sample", engine="cgstore") as ds:
        assert server.bytes_served == 0  # opening reads metadata from the reference file only
        one = ds.reflectance[2, 3].values  # one (light, view) image: one chunk
        assert 0 < server.bytes_served < size / 20
        with xr.open_dataset(h5_store, group="btf/sample", engine="cgstore") as ref:
            np.testing.assert_array_equal(one, ref.reflectance[2, 3].values)
    for group in store.list_datasets(h5_store):
        with (
            xr.open_dataset(refs, group=group.group, engine="cgstore") as a,
            xr.open_dataset(h5_store, group=group.group, engine="cgstore") as b,
        ):
            xr.testing.assert_identical(a.load(), b.load())
    tree = xr.open_datatree(refs, engine="cgstore")
    assert tree["particles/falling_cube"].attrs["cgstore_kind"] == "particles"


def test_a_reference_to_a_missing_chunk_is_refused(h5_store, tmp_path):
    refs = references.make_references(h5_store, url=str(h5_store))
    key = next(k for k in refs["refs"] if k.startswith("gaze/synthetic_walk/head_pitch/0"))
    del refs["refs"][key]
    path = tmp_path / "refs.json"
    path.write_text(json.dumps(refs))
    with xr.open_dataset(path, group="gaze/synthetic_walk", engine="cgstore") as ds:
        with pytest.raises(store.StoreError, match=r"variable 'head_pitch': chunk 0 is missing"):
            ds.head_pitch.load()

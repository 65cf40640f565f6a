"""The cgstore engine: datatree round trips, stored-layout dask chunks, file objects and URLs."""

from __future__ import annotations

import functools
import http.server
import io
import threading

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import store
from cgstore.formats.schemas import schema_of, validate


def test_datatree_written_back_by_xarray_stays_a_valid_store(sample_store, tmp_path):
    tree = xr.open_datatree(sample_store, engine="cgstore")
    assert "_NCProperties" not in tree.attrs
    out = tmp_path / "back.h5"
    tree.to_netcdf(out, engine="h5netcdf")
    groups = {i.group: i.kind for i in store.list_datasets(out)}
    assert groups["/particles/falling_cube"] == "particles"
    assert len(groups) == 6
    for group in groups:
        with xr.open_dataset(out, group=group, engine="cgstore") as ds:
            validate(ds, schema_of(ds, file=out, group=group), file=out, group=group)
            np.testing.assert_array_equal(
                ds[next(iter(ds.data_vars))].values,
                tree[group].dataset[next(iter(ds.data_vars))].values,
            )


def test_decoded_factors_follow_the_stored_layout(tmp_path, sample_datasets):
    path = tmp_path / "f.h5"
    f = sample_datasets["btf_factors/sample"]
    store.write_datasets(path, {"btf_factors/sample": f}, chunks={"y": 16, "x": 16})
    with xr.open_dataset(path, group="btf_factors/sample", engine="cgstore", chunks={}) as ds:
        refl = ds.reflectance
        n_blocks = int(np.prod(refl.data.numblocks))
        assert n_blocks > 1, "decoded as one giant chunk"
        assert refl.chunksizes["y"][0] == 16 and refl.chunksizes["x"][0] == 16
        assert refl.chunksizes["light"][0] == 1
        assert refl.encoding["preferred_chunks"]["y"] == 16
        eager = xr.open_dataset(path, group="btf_factors/sample", engine="cgstore")
        np.testing.assert_allclose(refl.values, eager.reflectance.values, rtol=1e-6)


def test_engine_reads_file_like_objects(sample_store):
    buffer = io.BytesIO(sample_store.read_bytes())
    with xr.open_dataset(buffer, group="particles/falling_cube", engine="cgstore") as ds:
        with store.open_dataset(sample_store, "particles/falling_cube") as ref:
            np.testing.assert_array_equal(ds.position.values, ref.position.values)
    with open(sample_store, "rb") as fh:
        tree = xr.open_datatree(fh, engine="cgstore")
        assert sorted(tree["btf"].children) == ["sample"]


@pytest.fixture()
def http_url(sample_store):
    """The sample store served by a real ``http.server`` on 127.0.0.1 (range requests)."""
    pytest.importorskip("aiohttp", reason="fsspec's HTTP filesystem needs aiohttp")

    class Handler(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # quiet
            pass

        def send_head(self):  # SimpleHTTPRequestHandler ignores Range: serve byte ranges
            rng = self.headers.get("Range")
            path = self.translate_path(self.path)
            data = open(path, "rb").read()  # noqa: SIM115 - small test file
            if rng and rng.startswith("bytes="):
                lo, _, hi = rng[6:].partition("-")
                lo, hi = int(lo), min(int(hi) if hi else len(data) - 1, len(data) - 1)
                body = data[lo : hi + 1]
                self.send_response(206)
                self.send_header("Content-Range", f"bytes {lo}-{hi}/{len(data)}")
            else:
                body = data
                self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Accept-Ranges", "bytes")
            self.end_headers()
            return io.BytesIO(body)

    handler = functools.partial(Handler, directory=str(sample_store.parent))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/{sample_store.name}"
    finally:
        server.shutdown()
        server.server_close()


def test_engine_reads_an_fsspec_http_url(http_url, sample_store):
    with xr.open_dataset(http_url, group="gaze/synthetic_walk", engine="cgstore") as ds:
        with store.open_dataset(sample_store, "gaze/synthetic_walk") as ref:
            xr.testing.assert_identical(ds.load(), ref.load())
    tree = xr.open_datatree(http_url, engine="cgstore")
    assert tree["descriptors/sample"].dataset.attrs["cgstore_kind"] == "descriptors"

"""Every kind written by cgstore reads back identically through cgstore and independent readers."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import store

GROUPS = [
    "btf/sample",
    "btf_factors/sample",
    "btf_basis/sample",
    "particles/falling_cube",
    "gaze/synthetic_walk",
    "descriptors/sample",
]


def _same_values(a: np.ndarray, b: np.ndarray) -> None:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind in "USO" or b.dtype.kind in "USO":
        assert [str(x) for x in a.ravel()] == [str(x) for x in b.ravel()]
    else:
        np.testing.assert_array_equal(a, b)


def _attr_equal(a: object, b: object) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("group", GROUPS)
def test_cgstore_engine_roundtrip(sample_store, sample_datasets, group):
    original = sample_datasets[group]
    with xr.open_dataset(sample_store, group=group, engine="cgstore", decode=False) as ds:
        assert dict(ds.sizes) == dict(original.sizes)
        assert set(ds.variables) == set(original.variables)
        assert set(ds.coords) == set(original.coords)
        for name in original.variables:
            assert ds[name].dims == original[name].dims, name
            assert ds[name].dtype.kind == original[name].dtype.kind, name
            _same_values(ds[name].values, original[name].values)
            assert ds[name].attrs.get("units") == original[name].attrs.get("units")
        for key, value in original.attrs.items():
            assert _attr_equal(ds.attrs[key], value), key


@pytest.mark.parametrize("group", GROUPS)
def test_h5netcdf_engine_reads_cgstore_files(sample_store, sample_datasets, group):
    original = sample_datasets[group]
    tree = xr.open_datatree(sample_store, engine="h5netcdf")
    ds = tree[group].to_dataset()
    for name in original.data_vars:
        assert ds[name].dims == original[name].dims
        _same_values(ds[name].values, original[name].values)
    assert ds.attrs["cgstore_kind"] == original.attrs["cgstore_kind"]
    tree.close()


@pytest.mark.parametrize("group", GROUPS)
def test_netcdf4_library_reads_cgstore_files(sample_store, sample_datasets, group):
    import netCDF4

    original = sample_datasets[group]
    with netCDF4.Dataset(sample_store) as nc:
        g = nc[group]
        assert {k: len(v) for k, v in g.dimensions.items()} == dict(original.sizes)
        for name in original.variables:
            var = g.variables[name]
            assert var.dimensions == original[name].dims
            _same_values(
                var[...].filled(np.nan) if np.ma.isMaskedArray(var[...]) else var[...],
                original[name].values,
            )
        assert g.getncattr("cgstore_kind") == original.attrs["cgstore_kind"]


def test_ncdump_reads_the_store(sample_store):
    ncdump = shutil.which("ncdump")
    if ncdump is None:
        # netCDF-C itself is exercised through netCDF4-python above; the ncdump binary is a
        # system package. CI installs it (.ci/run), so there its absence is a failure.
        if os.environ.get("CI"):
            pytest.fail("ncdump (netCDF-C) is not installed: apt-get install netcdf-bin")
        pytest.skip("ncdump not installed (apt-get install netcdf-bin)")
    out = subprocess.run(
        [ncdump, "-h", str(sample_store)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "group: btf" in out.stdout
    assert "float reflectance(light, view, channel, y, x)" in out.stdout
    assert "frame = UNLIMITED ; // (6 currently)" in out.stdout


def test_btf_factors_decode_to_a_lazy_btf(sample_store, sample_datasets):
    f = sample_datasets["btf_factors/sample"]
    with xr.open_dataset(sample_store, group="btf_factors/sample", engine="cgstore") as ds:
        assert ds.attrs["cgstore_kind"] == "btf"
        refl = ds.reflectance.values
    u, s, v = (np.asarray(f[n].values, np.float64) for n in ("U", "S", "V"))
    n_l, n_v = f.sizes["light"], f.sizes["view"]
    for c in range(3):
        expected = (u[c] * s[c]) @ v[c].reshape(len(s[c]), -1)
        np.testing.assert_allclose(
            refl[:, :, c].reshape(n_l * n_v, -1), expected, rtol=1e-5, atol=1e-6
        )


def test_open_datatree_cgstore_has_every_kind(sample_store):
    tree = xr.open_datatree(sample_store, engine="cgstore", decode=False)
    kinds = {tree[g].attrs["cgstore_kind"] for g in GROUPS}
    assert kinds == {"btf", "btf_factors", "btf_basis", "particles", "gaze", "descriptors"}
    tree.close()


def test_chunks_align_with_storage(tmp_path, sample_datasets):
    path = tmp_path / "c.h5"
    store.write_datasets(path, {"btf/a": sample_datasets["btf/sample"]}, chunks={"y": 8, "x": 16})
    with xr.open_dataset(path, group="btf/a", engine="cgstore", chunks={}) as ds:
        assert ds.reflectance.data.chunksize == (1, 1, 3, 8, 16)
        np.testing.assert_array_equal(
            ds.reflectance.data.compute(), sample_datasets["btf/sample"].reflectance.values
        )


def test_guess_can_open(sample_store, tmp_path):
    from cgstore.formats.backend import CgstoreBackendEntrypoint

    other = tmp_path / "plain.nc"
    xr.Dataset({"a": ("x", [1, 2])}).to_netcdf(other, engine="h5netcdf")
    entry = CgstoreBackendEntrypoint()
    assert entry.guess_can_open(sample_store)
    assert not entry.guess_can_open(other)
    assert not entry.guess_can_open(tmp_path / "missing.h5")


def test_dask_data_is_written_block_by_block(tmp_path, sample_datasets):
    import dask.array as da

    base = sample_datasets["btf/sample"]
    lazy = base.copy()
    lazy["reflectance"] = base.reflectance.copy(
        data=da.from_array(base.reflectance.values, chunks=(2, 3, 3, 7, 9))
    )
    path = tmp_path / "d.h5"
    store.write_datasets(path, {"btf/lazy": lazy}, chunks={"y": 8, "x": 8})
    with store.open_dataset(path, "btf/lazy") as ds:
        np.testing.assert_array_equal(ds.reflectance.values, base.reflectance.values)


@pytest.mark.parametrize("compression", ["gzip:1", "gzip:9:noshuffle", "lzf", "none"])
def test_compression_settings_are_applied(tmp_path, sample_datasets, compression):
    import h5py

    path = tmp_path / "z.h5"
    store.write_datasets(path, {"btf/a": sample_datasets["btf/sample"]}, compression=compression)
    with h5py.File(path) as f:
        dset = f["btf/a/reflectance"]
        expected = compression.split(":")[0]
        assert (dset.compression or "none") == expected
        if expected == "gzip":
            assert dset.compression_opts == int(compression.split(":")[1])
            assert dset.shuffle == ("noshuffle" not in compression)
    with store.open_dataset(path, "btf/a") as ds:
        np.testing.assert_array_equal(
            ds.reflectance.values, sample_datasets["btf/sample"].reflectance.values
        )

"""Format detection by content first, extension second; conversion through the registry."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import registry, store
from cgstore.formats.convert import convert
from cgstore.formats.errors import FormatError, SchemaError


def test_builtin_formats_are_registered():
    names = registry.formats()
    assert {"cgstore", "netcdf"} <= set(names)
    assert names["cgstore"].write is not None


def test_content_beats_extension(sample_store, tmp_path):
    odd = tmp_path / "store.dat"
    odd.write_bytes(sample_store.read_bytes())
    assert registry.detect(odd).name == "cgstore"


def test_generic_netcdf_maps_onto_a_schema(tmp_path, sample_datasets):
    plain = tmp_path / "plain.nc"
    ds = sample_datasets["btf/sample"].copy()
    ds.attrs = {"color_space": "linear_rgb", "sampling": "from a netCDF file"}
    ds.to_netcdf(plain, engine="h5netcdf")
    assert registry.detect(plain).name == "netcdf"
    out = tmp_path / "out.h5"
    written = convert(plain, out)
    assert written["groups"] == ["/btf/plain"]
    with store.open_dataset(out, "btf/plain") as back:
        np.testing.assert_array_equal(back.reflectance.values, ds.reflectance.values)
        assert back.attrs["source_file"] == str(plain)


def test_generic_netcdf3_file(tmp_path, sample_datasets):
    plain = tmp_path / "classic.nc"
    ds = sample_datasets["gaze/synthetic_walk"].copy()
    ds.to_netcdf(plain, engine="scipy", format="NETCDF3_64BIT")
    assert registry.detect(plain).name == "netcdf"
    out = tmp_path / "g.h5"
    convert(plain, out)
    with store.open_dataset(out) as back:
        np.testing.assert_allclose(back.head_pitch.values, ds.head_pitch.values)


def test_unmappable_netcdf_is_refused(tmp_path):
    plain = tmp_path / "other.nc"
    xr.Dataset({"temperature": ("x", [1.0, 2.0])}).to_netcdf(plain, engine="h5netcdf")
    with pytest.raises(
        SchemaError,
        match=r"other\.nc: no group maps onto a cgstore schema.*"
        r"pass --option kind=KIND",
    ):
        registry.read(plain)


def test_unknown_content_and_extension(tmp_path):
    mystery = tmp_path / "mystery.xyz"
    mystery.write_bytes(b"\x00\x01 nothing known")
    with pytest.raises(FormatError, match=r"mystery\.xyz: cannot tell its format .* pass --from"):
        registry.detect(mystery)
    with pytest.raises(FormatError, match=r"unknown format 'nope'; known formats: .*cgstore"):
        registry.read(mystery, "nope")
    with pytest.raises(
        FormatError,
        match=r"out\.xyz: cannot tell its format from its name; "
        r"pass --to",
    ):
        registry.detect(tmp_path / "out.xyz", for_writing=True)


def test_duplicate_registration_is_an_error():
    fmt = registry.get("cgstore")
    clone = registry.FileFormat(name="cgstore", description="impostor")
    with pytest.raises(ValueError, match="registered twice"):
        registry.register(clone)
    assert registry.get("cgstore") is fmt


def test_read_only_format_cannot_be_written(tmp_path, sample_datasets):
    with pytest.raises(FormatError, match=r"format 'netcdf' cannot be written; writable"):
        registry.write(tmp_path / "x.nc", {"btf/a": sample_datasets["btf/sample"]}, "netcdf")


def test_convert_rechunks_and_subsets(sample_store, tmp_path):
    import h5py

    out = tmp_path / "sub.h5"
    convert(sample_store, out, groups=["btf"], chunks="y=8,x=8", compression="lzf")
    assert [d.group for d in store.list_datasets(out)] == ["/btf/sample"]
    with h5py.File(out) as f:
        assert f["btf/sample/reflectance"].chunks == (1, 1, 3, 8, 8)
        assert f["btf/sample/reflectance"].compression == "lzf"

"""Zarr v3 as a second storage format: h5 -> zarr -> h5 equal, and plain zarr readers open it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import convert, inspect, samples, store
from cgstore.formats.schemas import KIND_ATTR, VERSION_ATTR

GROUPS = sorted(samples.sample_store_datasets())


def _assert_same_group(a: xr.Dataset, b: xr.Dataset, where: str) -> None:
    assert dict(a.sizes) == dict(b.sizes), where
    assert set(a.variables) == set(b.variables), where
    assert set(a.coords) == set(b.coords), where
    for name in a.variables:
        va, vb = a.variables[name], b.variables[name]
        assert va.dims == vb.dims, (where, name)
        if va.dtype.kind in "USOT":
            assert [str(x) for x in np.ravel(va.values)] == [str(x) for x in np.ravel(vb.values)]
        else:
            assert va.dtype == vb.dtype, (where, name)
            np.testing.assert_array_equal(va.values, vb.values, err_msg=f"{where}:{name}")
        assert set(va.attrs) == set(vb.attrs), (where, name)
        for key in va.attrs:
            np.testing.assert_equal(np.asarray(va.attrs[key]), np.asarray(vb.attrs[key]))
    assert set(a.attrs) == set(b.attrs), where
    for key in a.attrs:
        np.testing.assert_equal(np.asarray(a.attrs[key]), np.asarray(b.attrs[key]), err_msg=key)


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """The sample store as HDF5, converted to Zarr, and converted back to HDF5."""
    d = tmp_path_factory.mktemp("zarr_rt")
    h5, zs, back = d / "s.h5", d / "s.zarr", d / "back.h5"
    store.write_datasets(h5, samples.sample_store_datasets())
    convert.convert(h5, zs)
    convert.convert(zs, back)
    return h5, zs, back


@pytest.mark.parametrize("group", GROUPS)
def test_h5_to_zarr_to_h5_is_equal_array_by_array(stores, group):
    h5, zs, back = stores
    opened = [
        xr.open_dataset(p, group=group, engine="cgstore", decode=False) for p in (h5, zs, back)
    ]
    _assert_same_group(opened[0], opened[1], f"zarr {group}")
    _assert_same_group(opened[0], opened[2], f"back {group}")
    for ds in opened:
        ds.close()


def test_zarr_store_attributes_chunks_and_codecs_follow_the_hdf5_store(stores):
    import h5py
    import zarr

    h5, zs, _ = stores
    root = json.loads((zs / "zarr.json").read_text())
    assert root["attributes"][VERSION_ATTR] == store.STORE_VERSION
    group = zarr.open_group(zs, mode="r", path="btf/sample")
    assert group.attrs[KIND_ATTR] == "btf" and group.attrs[VERSION_ATTR] == 1
    refl = group["reflectance"]
    assert refl.metadata.dimension_names == ("light", "view", "channel", "y", "x")
    with h5py.File(h5) as f:
        assert refl.chunks == f["btf/sample/reflectance"].chunks
        assert f["btf/sample/reflectance"].compression_opts == 4
    codecs = {type(c).__name__: c for c in refl.metadata.codecs}
    blosc = codecs["BloscCodec"]
    assert (blosc.cname.value, blosc.clevel, blosc.shuffle.value) == ("zlib", 4, "shuffle")
    # every chunk is stored, also those equal to the fill value (missing ones are damage)
    n_chunks = int(np.prod([-(-s // c) for s, c in zip(refl.shape, refl.chunks, strict=True)]))
    assert refl.nchunks_initialized == n_chunks


def test_plain_xarray_reads_the_zarr_output_without_cgstore(stores):
    """A child process with no cgstore import: xr.open_zarr and open_datatree(engine='zarr')."""
    h5, zs, _ = stores
    code = f"""
import warnings, xarray as xr
warnings.simplefilter("error")
ds = xr.open_zarr({str(zs)!r}, group="particles/falling_cube")
assert ds.position.dims == ("frame", "particle", "space"), ds.position.dims
tree = xr.open_datatree({str(zs)!r}, engine="zarr")
walk = tree["gaze/synthetic_walk"]
print(float(tree["btf/sample"].reflectance.sum()), walk.attrs["cgstore_kind"])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    total, kind = out.stdout.split()
    with xr.open_dataset(h5, group="btf/sample", engine="cgstore") as ref:
        assert float(total) == pytest.approx(float(ref.reflectance.sum()), rel=1e-6)
    assert kind == "gaze"


def test_engine_decodes_factors_from_zarr_like_from_hdf5(stores):
    h5, zs, _ = stores
    with (
        xr.open_dataset(h5, group="btf_factors/sample", engine="cgstore") as a,
        xr.open_dataset(zs, group="btf_factors/sample", engine="cgstore", chunks={}) as b,
    ):
        assert b.reflectance.data.numblocks != (1,) * 5
        np.testing.assert_allclose(b.reflectance.values, a.reflectance.values, rtol=1e-6)
    tree = xr.open_datatree(zs, engine="cgstore")
    assert tree.attrs[VERSION_ATTR] == store.STORE_VERSION
    assert tree["descriptors/sample"].attrs[KIND_ATTR] == "descriptors"


def test_inspect_and_validate_work_on_zarr(stores):
    h5, zs, _ = stores
    a, b = inspect.describe_store(h5), inspect.describe_store(zs)
    assert b["valid"] and [g["path"] for g in a["groups"]] == [g["path"] for g in b["groups"]]
    va = {(g["path"], v["name"]): v for g in a["groups"] for v in g["variables"]}
    vb = {(g["path"], v["name"]): v for g in b["groups"] for v in g["variables"]}
    assert va.keys() == vb.keys()
    for key in va:
        assert (va[key]["shape"], va[key]["dims"]) == (vb[key]["shape"], vb[key]["dims"]), key
    refl = vb[("/btf/sample", "reflectance")]
    assert refl["compression"] == "blosc:zlib:4+shuffle" and refl["ratio"] > 1
    # the same deflate over the same shuffled bytes: the HDF5 store's size, within 2 %
    stored_h5 = va[("/btf/sample", "reflectance")]["stored_bytes"]
    assert abs(refl["stored_bytes"] - stored_h5) <= 0.02 * stored_h5
    stats = inspect.describe_store(zs, "particles/falling_cube", stats=True)
    mass = next(v for v in stats["groups"][0]["variables"] if v["name"] == "mass")
    with xr.open_dataset(h5, group="particles/falling_cube", engine="cgstore") as ref:
        assert mass["stats"]["mean"] == pytest.approx(float(ref.mass.mean()), rel=1e-6)
    assert inspect.validate_store(zs)["valid"]


def test_convert_chooses_zarr_by_suffix_content_or_to(tmp_path, stores):
    from cgstore.formats import registry

    h5, zs, _ = stores
    assert registry.detect(zs).name == "zarr"
    assert registry.detect(tmp_path / "new.zarr", for_writing=True).name == "zarr"
    out = tmp_path / "plain_dir"
    assert convert.convert(h5, out, to_format="zarr", groups=["gaze"])["format"] == "zarr"
    assert registry.detect(out).name == "zarr"
    assert [i.group for i in store.list_datasets(out)] == ["/gaze/synthetic_walk"]


def test_float16_policy_matches_the_hdf5_store(tmp_path):
    from cgstore.formats.schemas import btf

    refl = np.linspace(0, 2, 2 * 2 * 3 * 4 * 4).reshape(2, 2, 3, 4, 4).astype(np.float16)
    ds = btf.from_numpy(refl, [0, 1], [0, 0], [0, 1], [0, 0])
    for half, stored in (("float32", np.float32), ("bits", np.uint16)):
        zs, h5 = tmp_path / f"{half}.zarr", tmp_path / f"{half}.h5"
        with pytest.warns(store.HalfPrecisionWarning) if half == "bits" else _nothing():
            store.write_dataset(zs, "btf/h", ds, half=half)
        with pytest.warns(store.HalfPrecisionWarning) if half == "bits" else _nothing():
            store.write_dataset(h5, "btf/h", ds, half=half)
        assert xr.open_zarr(zs, group="btf/h").reflectance.dtype == stored
        with (
            xr.open_dataset(zs, group="btf/h", engine="cgstore") as a,
            xr.open_dataset(h5, group="btf/h", engine="cgstore") as b,
        ):
            assert a.reflectance.dtype == b.reflectance.dtype
            np.testing.assert_array_equal(a.reflectance.values, refl.astype(a.reflectance.dtype))


def _nothing():
    import contextlib

    return contextlib.nullcontext()


def test_cli_convert_inspect_validate_on_zarr(tmp_path, stores, capsys):
    from cgstore.tools.cli import main

    h5, _, _ = stores
    out = tmp_path / "cli.zarr"
    assert main(["convert", str(h5), str(out), "--group", "gaze", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "zarr"
    assert main(["convert", str(h5), str(out), "--group", "gaze"]) == 1
    assert "already exists; pass --force" in capsys.readouterr().err
    assert main(["convert", str(h5), str(out), "--force", "--group", "gaze"]) == 0
    assert main(["validate", str(out)]) == 0
    assert "/gaze/synthetic_walk: gaze v1 ok" in capsys.readouterr().out
    assert main(["inspect", str(out), "gaze/synthetic_walk"]) == 0
    assert "blosc:zlib:4+shuffle" in capsys.readouterr().out
    assert main(["convert", str(out), str(tmp_path / "back.h5")]) == 0

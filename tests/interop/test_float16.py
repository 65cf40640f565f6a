"""float16 variables: default output opens in netCDF-C; half precision only as opt-in bits."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import registry, store
from cgstore.formats.blocks import iter_blocks, variable_info
from cgstore.formats.errors import ParameterError
from cgstore.formats.schemas import btf
from foreign import XARRAY_NETCDF4, netcdf4_walk, run_python, run_tool


def _half_btf() -> xr.Dataset:
    rng = np.random.default_rng(1)
    refl = rng.uniform(0, 4, (2, 3, 3, 4, 5)).astype(np.float16)
    return btf.from_numpy(refl, [0.0, 0.5], [0.0, 1.0], [0.0, 0.2, 0.4], [0.0, 1.0, 2.0])


def test_float16_is_widened_to_float32_by_default_and_opens_in_netcdf_c(tmp_path):
    ds = _half_btf()
    path = tmp_path / "h.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default is silent
        store.write_datasets(path, {"btf/h": ds})
    seen = netcdf4_walk(path, "/btf/h/reflectance")
    assert seen["/btf/h"]["reflectance"] == ["float32", [2, 3, 3, 4, 5]]
    proc = run_python(XARRAY_NETCDF4, path, "btf/h")  # xarray's default engine for .h5
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["reflectance"] == "float32"
    assert run_tool("ncdump", "-h", path).returncode == 0
    with store.open_dataset(path, "btf/h") as back:  # widening is exact
        np.testing.assert_array_equal(back.reflectance.values, ds.reflectance.values)


def test_float16_bits_are_an_opt_in_that_warns_and_decodes_exactly(tmp_path):
    ds = _half_btf()
    path = tmp_path / "bits.h5"
    with pytest.warns(store.HalfPrecisionWarning, match="reflectance stored as float16 bits"):
        store.write_datasets(path, {"btf/h": ds}, half="bits")
    seen = netcdf4_walk(path, "/btf/h/reflectance")  # netCDF-C opens it: integers
    assert seen["/btf/h"]["reflectance"][0] == "uint16"
    with store.open_dataset(path, "btf/h") as back:
        assert back.reflectance.dtype == np.float16
        assert "cgstore_dtype" not in back.reflectance.attrs
        np.testing.assert_array_equal(back.reflectance.values, ds.reflectance.values)
    with store.open_dataset(path, "btf/h", chunks={}) as lazy:
        assert lazy.reflectance.dtype == np.float16
        np.testing.assert_array_equal(lazy.reflectance.values, ds.reflectance.values)
    blocks = list(iter_blocks(path, "btf/h", "reflectance", "y", length=2))
    assert {b.data.dtype for b in blocks} == {np.dtype(np.float16)}
    np.testing.assert_array_equal(
        np.concatenate([b.data for b in blocks], axis=3), ds.reflectance.values
    )
    assert variable_info(path, "btf/h", "reflectance")["dtype"] == np.float16


def test_unknown_half_encoding_is_refused(tmp_path):
    with pytest.raises(ParameterError, match=r"half='float8'; expected one of float32, bits"):
        store.write_datasets(tmp_path / "x.h5", {"btf/h": _half_btf()}, half="float8")


def test_bonn_dfmf_conversion_opens_in_netcdf_c(tmp_path):
    from btf_bonn_fixtures import factors_dataset

    src = tmp_path / "m.btf"
    registry.write(src, {"btf/m": factors_dataset()})  # a DFMF: U is float16 in the file
    from cgstore.formats.convert import convert

    convert(src, tmp_path / "m.h5")
    seen = netcdf4_walk(tmp_path / "m.h5")
    group = next(g for g, v in seen.items() if "U" in v)
    assert seen[group]["U"][0] == "float32"
    assert run_tool("ncdump", "-h", tmp_path / "m.h5").returncode == 0

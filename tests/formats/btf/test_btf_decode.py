"""Decoding btf_factors: lazy full decode, subset decode that reads only what it needs."""

from __future__ import annotations

from pathlib import Path

import dask.array as da
import numpy as np
import pytest
from btf_bonn_fixtures import factors_dataset
from cgstore.formats.btf_decode import decode_dataset, decode_factors
from cgstore.formats.color_models import get_color_model
from cgstore.formats.errors import FormatError, ParameterError, SchemaError
from cgstore.formats.readers.ubo2014 import read_ubo2014, write_ubo2014
from cgstore.formats.schemas import btf_factors
from cgstore.formats.store import open_dataset, write_datasets

N_L, N_V, H, W = 4, 3, 12, 10


def ground_truth(seed: int = 0) -> np.ndarray:
    """A positive HDR BTF (light, view, channel, y, x); coded channels have rank <= 4."""
    rng = np.random.default_rng(seed)
    model = get_color_model("yuv_log")
    rows = N_L * N_V
    coded = np.empty((N_L, N_V, 3, H, W))
    for c, scale in enumerate((1.0, 0.05, 0.05)):
        a = rng.normal(size=(rows, 3)) * scale
        b = rng.normal(size=(3, H * W))
        coded[:, :, c] = (a @ b).reshape(N_L, N_V, H, W)
    coded[:, :, 0] += 1.0  # log Y in about -5 .. 7: HDR values far above 1
    return model.decode(coded, axis=2)


def factorise(refl: np.ndarray, model_name: str = "yuv_log", rank: int = 4):
    """Per-channel truncated SVD of the coded BTF (numpy; the reference factorisation)."""
    model = get_color_model(model_name)
    coded = model.encode(refl, axis=2)
    U = np.zeros((3, N_L * N_V, rank))
    S = np.zeros((3, rank))
    V = np.zeros((3, rank, H, W))
    for c in range(3):
        u, s, vt = np.linalg.svd(coded[:, :, c].reshape(N_L * N_V, H * W), full_matrices=False)
        U[c], S[c], V[c] = u[:, :rank], s[:rank], vt[:rank].reshape(rank, H, W)
    return btf_factors.from_numpy(
        U.astype(np.float32),
        S,
        V.astype(np.float32),
        np.linspace(0, 1, N_L),
        np.zeros(N_L),
        np.linspace(0, 1, N_V),
        np.zeros(N_V),
        color_space=model.color_space,
        color_model=model.config(),
        sampling="test",
    )


def test_lazy_decode_matches_the_ground_truth():
    truth = ground_truth()
    assert truth.max() > 100  # HDR
    ds = decode_dataset(factorise(truth))
    assert ds.attrs["cgstore_kind"] == "btf" and ds.attrs["color_space"] == "linear_rgb"
    assert isinstance(ds.reflectance.data, da.Array)
    np.testing.assert_allclose(ds.reflectance.values, truth, rtol=2e-4)


def test_dfmf_file_decodes_to_the_ground_truth_to_half_precision(tmp_path):
    truth = ground_truth(1)
    write_ubo2014(tmp_path / "t.btf", {"x": factorise(truth)})
    factors = read_ubo2014(tmp_path / "t.btf")["btf/t"]
    assert factors.U.dtype == np.float16
    decoded = decode_dataset(factors).reflectance.values
    # independent anchor: float64 numpy reconstruction of the file's (half) factors
    U = factors.U.values.astype(np.float64)
    SV = factors.S.values[..., None, None].astype(np.float64) * factors.V.values
    coded = np.einsum("crk,ckyx->rcyx", U, SV).reshape(N_L, N_V, 3, H, W)
    anchor = get_color_model("yuv_log").decode(coded, axis=2)
    np.testing.assert_allclose(decoded, anchor, rtol=2e-5)
    # against the truth: half-precision factors (11-bit mantissa) -> log Y error ~1e-3
    rel = np.abs(decoded - truth) / truth.max(axis=2, keepdims=True)
    assert rel.max() < 2e-2
    assert np.median(rel) < 2e-3


def test_subset_decode_equals_the_full_decode_and_reads_only_what_it_needs(tmp_path):
    ds = factors_dataset(6, 5, 384, 384, (8, 4, 4), model="ylog_uv", seed=4)
    path = tmp_path / "f.h5"
    write_datasets(path, {"btf/f": ds}, chunks={"y": 64, "x": 64})
    full = decode_dataset(ds).reflectance
    lights, views, region = [4, 1], slice(1, 4), (70, 10, 5, 20)  # x0, y0, w, h
    part = decode_factors(path, "btf/f", lights=lights, views=views, region=region)
    expected = full.isel(light=lights, view=views, y=slice(10, 30), x=slice(70, 75)).values
    np.testing.assert_allclose(part, expected, rtol=1e-5, atol=1e-6)
    assert part.shape == (2, 3, 3, 20, 5)

    io = Path("/proc/self/io")
    before = int(io.read_text().split("rchar: ")[1].split()[0])
    decode_factors(path, "btf/f", lights=[0], views=[0], region="0,0,8,8")
    read = int(io.read_text().split("rchar: ")[1].split()[0]) - before
    size = path.stat().st_size
    assert size > 5_000_000
    assert read < size / 10, (read, size)  # one 64x64 tile of V per group, a few rows of U


def test_components_read_from_a_store(tmp_path):
    ds = factors_dataset(3, 2, 6, 5, (3, 2, 2), model="rgb", seed=2)
    write_datasets(tmp_path / "c.h5", {"btf/c": ds})
    U, S, V = (ds[n].values.astype(np.float64) for n in ("U", "S", "V"))
    k1 = np.einsum("grk,gk,gkyx->gryx", U[:, :, :1], S[:, :1], V[:, :1])
    expected = k1.reshape(3, 3, 2, 6, 5).transpose(1, 2, 0, 3, 4)
    got = decode_factors(tmp_path / "c.h5", "btf/c", components=1)
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-7)


def test_lazy_decode_of_a_stored_dataset_with_a_mean(tmp_path):
    rng = np.random.default_rng(5)
    U = rng.normal(size=(1, 2 * 3 * 3, 2)).astype(np.float32)
    S = np.array([[2.0, 1.0]])
    V = rng.normal(size=(1, 2, 4, 4)).astype(np.float32)
    mean = rng.uniform(1, 2, (1, 18)).astype(np.float32)
    ds = btf_factors.from_numpy(U, S, V, [0, 1], [0, 0], [0, 1, 2], [0, 0, 0], mean=mean)
    write_datasets(tmp_path / "m.h5", {"btf/m": ds})
    lazy = open_dataset(tmp_path / "m.h5", "btf/m", chunks={}, decode=False)
    out = decode_dataset(lazy)
    B = np.einsum("rk,k,kyx->ryx", U[0], S[0], V[0]) + mean[0][:, None, None]
    np.testing.assert_allclose(
        out.reflectance.values, B.reshape(2, 3, 3, 4, 4), rtol=1e-5, atol=1e-6
    )
    sub = decode_factors(tmp_path / "m.h5", "btf/m", lights=1, views=[2, 0])
    np.testing.assert_allclose(sub, B.reshape(2, 3, 3, 4, 4)[[1]][:, [2, 0]], rtol=1e-5, atol=1e-6)


def test_decode_errors(tmp_path):
    ds = factors_dataset(3, 2, 6, 5, (1, 1, 1))
    write_datasets(tmp_path / "e.h5", {"btf/e": ds})
    with pytest.raises(FormatError, match=r"lights \[7\] out of range 0..2"):
        decode_factors(tmp_path / "e.h5", "btf/e", lights=[7])
    with pytest.raises(ParameterError, match="region must have 4 values x0,y0,w,h"):
        decode_factors(tmp_path / "e.h5", "btf/e", region=(1, 2))
    with pytest.raises(ParameterError, match="x0, y0 must be >= 0 and w, h >= 1"):
        decode_factors(tmp_path / "e.h5", "btf/e", region=(3, 3, 0, 5))
    with pytest.raises(
        ParameterError, match=r"e.h5:/btf/e: region x0,y0,w,h=4,0,2,6 lies outside the texture"
    ):
        decode_factors(tmp_path / "e.h5", "btf/e", region="4,0,2,6")
    with pytest.raises(FormatError, match="components must be >= 1"):
        decode_factors(tmp_path / "e.h5", "btf/e", components=0)
    with pytest.raises(SchemaError, match="expects a 'btf_factors' dataset, got 'btf'"):
        decode_dataset(decode_dataset(ds))


def test_generated_material_through_dfmf_matches_the_generator_to_half_precision(tmp_path):
    """Generator ground truth -> paper's colour model -> full-rank SVD -> DFMF -> decode."""
    from cgstore.btfstore.sampling import ubo2003
    from cgstore.btfstore.synthesis.generator import generated_btf

    lights, views = ubo2003().subset(list(range(0, 81, 8))), ubo2003().subset([0, 7, 30, 60])
    truth_ds = generated_btf("wood", lights, views, size=8, seed=1)
    truth = truth_ds.reflectance.values.astype(np.float64)
    assert truth.max() > 1.0  # highlights above 1: HDR
    model = get_color_model("yuv_log")
    coded = model.encode(truth, axis=2)
    n_l, n_v = truth.shape[:2]
    rank = min(n_l * n_v, 64)
    U = np.zeros((3, n_l * n_v, rank))
    S = np.zeros((3, rank))
    V = np.zeros((3, rank, 8, 8))
    for c in range(3):
        u, s, vt = np.linalg.svd(coded[:, :, c].reshape(n_l * n_v, 64), full_matrices=False)
        U[c], S[c], V[c] = u[:, :rank], s[:rank], vt[:rank].reshape(rank, 8, 8)
    factors = btf_factors.from_numpy(
        U.astype(np.float32),
        S,
        V.astype(np.float32),
        truth_ds.light_theta.values,
        truth_ds.light_phi.values,
        truth_ds.view_theta.values,
        truth_ds.view_phi.values,
        color_space=model.color_space,
        color_model=model.config(),
        sampling=truth_ds.attrs["sampling"],
    )
    write_ubo2014(tmp_path / "wood.btf", {"x": factors})
    decoded = decode_dataset(read_ubo2014(tmp_path / "wood.btf")["btf/wood"]).reflectance.values
    # half precision: 11 significant bits per factor entry -> ~1e-3 relative in log Y
    rel = np.abs(decoded - truth) / np.maximum(truth.max(axis=2, keepdims=True), 1e-3)
    assert np.median(rel) < 2e-3, np.median(rel)
    assert np.percentile(rel, 99) < 2e-2, np.percentile(rel, 99)


@pytest.mark.parametrize("model", ["yuv_log", "ycocg", "rgb"])
def test_engine_library_and_cli_label_decoded_channels_alike(tmp_path, model):
    """Decoded data are linear RGB, named R, G, B by the engine, decoded_btf and `btf decode`."""
    import json

    from cgstore.formats.btf_decode import decoded_btf
    from cgstore.tools.cli import main

    ds = factors_dataset(3, 2, 6, 5, (2, 2, 2), model=model, seed=1)
    # the factors carry the coded channel names, as `btf compress` writes them
    ds = ds.assign_coords(channel=get_color_model(model).coded_names(["R", "G", "B"]))
    path = tmp_path / "f.h5"
    write_datasets(path, {"btf/f": ds})
    coded = [str(c) for c in ds["channel"].values]
    engine = open_dataset(path, "btf/f")
    lib = decoded_btf(path, None, lights=[2, 0], region="1,2,3,4")
    out = tmp_path / "d.h5"
    args = ["btf", "decode", str(path), str(out), "--lights", "2,0", "--region", "1,2,3,4"]
    import contextlib
    import io

    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main([*args, "--json"]) == 0
    report = json.loads(text.getvalue())
    cli = open_dataset(out, report["group"])
    for decoded in (engine, lib, cli):
        assert [str(c) for c in decoded["channel"].values] == ["R", "G", "B"]
        assert decoded.attrs["color_space"] == "linear_rgb"
    assert report["channel"] == ["R", "G", "B"] and report["shape"] == [2, 2, 3, 4, 3]
    assert (coded != ["R", "G", "B"]) == (model != "rgb")
    expected = engine.reflectance.isel(light=[2, 0], y=slice(2, 6), x=slice(1, 4)).values
    np.testing.assert_allclose(lib.reflectance.values, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(cli.reflectance.values, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(cli["light_theta"].values, ds["light_theta"].values[[2, 0]])

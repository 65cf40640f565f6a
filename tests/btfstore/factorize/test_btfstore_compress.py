"""The paper's pipeline on a generated BTF: range reduction, per-channel ranks, btf_factors."""

import json

import numpy as np
import pytest
from cgstore.btfstore import sampling
from cgstore.btfstore.factorize.accuracy import abrdf_rmse, projection_error
from cgstore.btfstore.factorize.compress import compress_btf, parse_ranks
from cgstore.btfstore.factorize.matrix import BTFMatrix
from cgstore.btfstore.synthesis import generator
from cgstore.formats import store
from cgstore.formats.color_models import color_model_from_config, get_color_model
from cgstore.formats.errors import ParameterError

LIGHTS = sampling.ubo2003().subset(range(0, 81, 4))  # 21 directions


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    path = tmp_path_factory.mktemp("gen") / "leather.h5"
    generator.write_generated(path, "btf/leather", "leather", LIGHTS, LIGHTS, size=(6, 8), seed=3)
    rgb = store.open_dataset(path).reflectance.values.astype(np.float64)
    return path, rgb


def _decode(ds):
    """Rebuild (light, view, channel, y, x) from the factors (independent of btf_decode)."""
    nl, nv, ny, nx = ds.sizes["light"], ds.sizes["view"], ds.sizes["y"], ds.sizes["x"]
    cpg = int(ds.attrs["channels_per_group"])
    out = []
    for g in range(ds.sizes["group"]):
        k = int(ds["rank"][g])
        U = ds["U"].values[g, :, :k].astype(np.float64)
        V = ds["V"].values[g, :k].reshape(k, -1).astype(np.float64)
        out.append((U * ds["S"].values[g, :k]) @ V)
    coded = np.stack(out).reshape(len(out), nl, nv, cpg, ny, nx)
    coded = np.moveaxis(coded, 0, 3).reshape(nl, nv, len(out) * cpg, ny, nx)
    return color_model_from_config(json.loads(ds.attrs["color_model"])).decode(coded, axis=2)


@pytest.mark.parametrize("method", ["empca", "merge"])
def test_dfmf_full_rank_is_lossless_and_rank_errors_are_reported(tmp_path, generated, method):
    path, rgb = generated
    out = tmp_path / "f.h5"
    report = compress_btf(
        path, None, out, ranks="48,48,48", method=method, tol=1e-12, max_iter=200, rows_per_block=2
    )
    ds = store.open_dataset(out, "btf_factors/leather", decode=False).load()
    assert ds.attrs["color_space"] == "yuv_log" and int(ds.attrs["channels_per_group"]) == 1
    assert list(ds["channel"].values) == ["logY", "U/Y", "V/Y"]
    assert [g.rank for g in report.groups] == [48, 48, 48]  # = texels: exact up to float32
    decoded = _decode(ds)
    scale = np.abs(rgb).max()
    assert np.abs(decoded - rgb).max() < 1e-3 * scale
    lossy = compress_btf(
        path, None, out, "btf_factors/lossy", ranks="6,3,3", method=method, rows_per_block=2
    )
    assert [g.rank for g in lossy.groups] == [6, 3, 3]
    # the reported errors are the paper's projection errors of the coded channels
    coded = get_color_model("yuv_log").encode(rgb, axis=2)
    ds2 = store.open_dataset(out, "btf_factors/lossy", decode=False).load()
    for c, g in enumerate(lossy.groups):
        B = coded[:, :, c].reshape(-1, 48)
        U = ds2["U"].values[c, :, : g.rank].astype(np.float64)
        eps = np.linalg.norm(B - U @ (U.T @ B)) / np.linalg.norm(B)
        assert g.relative_error == pytest.approx(eps, rel=1e-3)
        matrix = BTFMatrix(path, "btf/leather", channels=(c,), color_model=lossy.color_model)
        assert projection_error(matrix, U) == pytest.approx(eps, rel=1e-4)


def test_fmf_layout_and_error_measures(tmp_path, generated):
    path, rgb = generated
    out = tmp_path / "fmf.h5"
    compress_btf(path, None, out, ranks=10, layout="fmf", color_model=None, rows_per_block=3)
    ds = store.open_dataset(out, decode=False).load()
    assert ds.sizes["group"] == 1 and int(ds.attrs["channels_per_group"]) == 3
    assert ds.attrs["color_space"] == "linear_rgb"
    k = int(ds["rank"][0])
    U, S = ds["U"].values[0, :, :k].astype(float), ds["S"].values[0, :k]
    V = ds["V"].values[0, :k].reshape(k, -1).astype(float)
    matrix = BTFMatrix(path, "btf/leather", rows_per_block=3)
    rmse = abrdf_rmse(matrix, U, S, V)
    recon = ((U * S) @ V).reshape(21, 21, 3, 48)
    ref = rgb.reshape(21, 21, 3, 48)
    expected = np.sqrt(((ref - recon) ** 2).mean(axis=(0, 1))).mean(axis=1)  # Eq. 11 per channel
    np.testing.assert_allclose(rmse, expected, rtol=1e-4)


def test_bad_requests(tmp_path, generated):
    path, _ = generated
    with pytest.raises(ParameterError, match="2 ranks given for 3 channel groups"):
        compress_btf(path, None, tmp_path / "x.h5", ranks="5,5")
    with pytest.raises(ParameterError, match="ranks must be >= 1"):
        parse_ranks("5,0")
    with pytest.raises(ParameterError, match="unknown method 'svd'"):
        compress_btf(path, None, tmp_path / "x.h5", ranks=3, method="svd")
    compress_btf(path, None, tmp_path / "y.h5", ranks=2, rows_per_block=6)
    with pytest.raises(ParameterError, match="is a 'btf_factors' dataset, expected 'btf'"):
        compress_btf(tmp_path / "y.h5", None, tmp_path / "z.h5", ranks=2)


def test_progress_events_name_the_channel_groups(tmp_path, generated):
    """EM-PCA pass events (on_pass) and per-group events (progress): one Progress type."""
    path, _ = generated
    passes, groups = [], []
    report = compress_btf(
        path,
        None,
        tmp_path / "p.h5",
        ranks="4,2,2",
        max_iter=3,
        rows_per_block=2,
        progress=groups.append,
        on_pass=passes.append,
    )
    assert [str(e).split(":")[0] for e in groups] == ["logY", "U/Y", "V/Y"]
    assert [e.value for e in groups] == pytest.approx([g.relative_error for g in report.groups])
    plans = [e for e in passes if e.part is None]
    assert len(plans) == 1 and str(plans[0]).startswith("read plan: ")
    passes = [e for e in passes if e.part is not None]
    assert {e.part for e in passes} == {0, 1, 2} and all(e.advance == 1 for e in passes)
    first = [e for e in passes if e.part == 0]
    assert first[0].startswith("logY: pass ") and len(first) == report.groups[0].iterations
    assert first[-1].value == pytest.approx(report.groups[0].relative_error, rel=1e-6)

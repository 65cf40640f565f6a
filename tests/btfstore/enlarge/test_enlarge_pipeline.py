"""Enlargement inputs (sec. 3.2), Eq. 11 and the pipeline end to end on a stored wood BTF."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from cgstore.btfstore.enlarge.error import abrdf_rmse_columns, region_rmse
from cgstore.btfstore.enlarge.inputs import constraint_pairs, parse_region, prepare_inputs
from cgstore.btfstore.enlarge.pipeline import enlarge_btf, paper_lambda
from cgstore.formats.color_models import get_color_model
from cgstore.formats.errors import ParameterError


def _stored(path):
    with h5py.File(path) as f:
        g = f["btf/wood"]
        return np.asarray(g["reflectance"][...], np.float64), np.asarray(g["light_theta"][...])


@pytest.fixture(scope="module")
def inputs(wood_store, tmp_path_factory):
    return prepare_inputs(
        wood_store,
        "btf/wood",
        "4,0,16,16",
        constraints="random10",
        target_region="16,0,16,16",
        rank=192,  # full rank of the 8 x 8 x 3 = 192-row matrix: no truncation
        work_dir=tmp_path_factory.mktemp("inputs"),
        seed=2,
    )


def test_sample_svd_reproduces_the_coded_crop(wood_store, inputs):
    refl, _ = _stored(wood_store)
    coded = get_color_model("yuv_log").encode(refl[..., 0:16, 4:20], axis=2)
    B = coded.reshape(-1, 256)
    U = inputs.sample.U
    np.testing.assert_allclose(U.T @ U, np.eye(U.shape[1]), atol=1e-10)
    np.testing.assert_allclose(U @ inputs.Z.reshape(U.shape[1], -1), B, atol=1e-9)
    np.testing.assert_allclose(inputs.sample.S, np.linalg.svd(B, compute_uv=False)[:192])


def test_constraint_images_and_rows(wood_store, inputs):
    refl, lt = _stored(wood_store)
    model = get_color_model("yuv_log")
    c = inputs.constraints
    assert c.pairs[0] == (int(np.argmin(lt)), int(np.argmin(lt))) and len(c.pairs) == 10
    for i, (li, vi) in enumerate(c.pairs):
        img = model.encode(refl[li, vi], axis=0)
        np.testing.assert_allclose(c.images[3 * i : 3 * i + 3], img[:, 0:16, 16:32], atol=1e-12)
        np.testing.assert_allclose(c.sample_images[3 * i : 3 * i + 3], img[:, 0:16, 4:20])
    # A z reproduces C_S exactly when the SVD is not truncated
    Zs = inputs.Z.reshape(inputs.Z.shape[0], -1)
    np.testing.assert_allclose(inputs.A @ Zs, c.sample_images.reshape(30, -1), atol=1e-9)


def test_mean_colour_image_is_averaged_in_linear_rgb(wood_store, tmp_path):
    refl, lt = _stored(wood_store)
    inp = prepare_inputs(
        wood_store, None, "0,0,16,16", constraints="mean", rank=8, work_dir=tmp_path
    )
    top = int(np.argmin(lt))
    expected = get_color_model("yuv_log").encode(refl[:, top].mean(axis=0), axis=0)
    np.testing.assert_allclose(inp.constraints.images, expected, atol=1e-12)
    assert inp.constraints.pairs == [(-1, top)]
    np.testing.assert_allclose(inp.constraints.weights.sum(axis=1), 1.0)


def test_mean_colour_definitions_and_which_one_a_z_reproduces(wood_store, inputs, tmp_path):
    refl, lt = _stored(wood_store)
    model = get_color_model("yuv_log")
    top = int(np.argmin(lt))
    full = {}
    for how, expected in (
        ("sum", model.encode(refl[:, top].sum(axis=0), axis=0)),
        ("coded", model.encode(refl[:, top], axis=1).mean(axis=0)),
    ):
        full[how] = prepare_inputs(
            wood_store,
            None,
            "4,0,16,16",
            constraints="mean",
            target_region="16,0,16,16",
            work_dir=tmp_path,
            sample=inputs.sample,  # rank 192: the sample SVD is exact
            mean_colour=how,
        )
        np.testing.assert_allclose(full[how].constraints.images, expected[:, :, 16:32], atol=1e-12)
    # Eq. 10's sum is the average with log Y larger by ln(lights); U/Y, V/Y unchanged
    avg = prepare_inputs(
        wood_store,
        None,
        "4,0,16,16",
        constraints="mean",
        target_region="16,0,16,16",
        work_dir=tmp_path,
        sample=inputs.sample,
    )
    shift = full["sum"].constraints.images - avg.constraints.images
    np.testing.assert_allclose(shift[0], np.log(8), atol=1e-3)  # eps = 1e-5 in log(Y + eps)
    np.testing.assert_allclose(shift[1:], 0, atol=1e-3)
    # only the coded average is what the QP rows A (mean of the coded rows) form on the sample
    Zs = inputs.Z.reshape(inputs.Z.shape[0], -1)
    A = full["coded"].A
    np.testing.assert_allclose(
        A @ Zs, full["coded"].constraints.sample_images.reshape(3, -1), atol=1e-9
    )
    jensen = avg.constraints.sample_images.reshape(3, -1) - A @ Zs
    assert jensen[0].mean() > 0.01  # log of the mean > mean of the logs
    with pytest.raises(ParameterError, match="unknown mean colour definition 'median'"):
        prepare_inputs(
            wood_store,
            None,
            "4,0,16,16",
            constraints="mean",
            work_dir=tmp_path,
            sample=inputs.sample,
            target_region="16,0,16,16",
            mean_colour="median",
        )


def test_regions_outside_the_target_are_rejected(wood_store, tmp_path):
    with pytest.raises(
        ParameterError,
        match=r"sample region x0,y0,w,h=20,0,16,16 lies outside the "
        r"texture of 32 x 16 texels",
    ):
        prepare_inputs(wood_store, None, "20,0,16,16", rank=4, work_dir=tmp_path)
    with pytest.raises(ParameterError, match="target region x0,y0,w,h=0,8,16,16 lies outside"):
        prepare_inputs(
            wood_store, None, "0,0,16,16", target_region="0,8,16,16", rank=4, work_dir=tmp_path
        )
    with pytest.raises(ParameterError, match="region must have 4 values"):
        parse_region("1,2,3")
    with pytest.raises(ParameterError, match="unknown constraint set 'five'"):
        constraint_pairs("five", np.zeros(3), np.zeros(3))


def test_eq11_matches_btfstore_errors_for_one_channel(tmp_path):
    from cgstore.btfstore.factorize.accuracy import abrdf_rmse
    from cgstore.btfstore.factorize.matrix import BTFMatrix
    from cgstore.formats import store
    from cgstore.formats.schemas import btf

    rng = np.random.default_rng(0)
    refl = rng.random((3, 2, 1, 4, 5)).astype(np.float32)
    ds = btf.from_numpy(refl, [0, 0.5, 1], [0] * 3, [0, 0.5], [0, 0], channel=["Y"])
    path = tmp_path / "one.h5"
    with store.create(path) as st:
        st.write_dataset("btf/one", ds)
    B = refl.reshape(6, 20).astype(np.float64)
    U, S, Vt = np.linalg.svd(B, full_matrices=False)
    k = 2
    approx = (U[:, :k] * S[:k]) @ Vt[:k]
    ref = abrdf_rmse(BTFMatrix(path, "btf/one"), U[:, :k], S[:k], Vt[:k])
    assert abrdf_rmse_columns(B, approx) == pytest.approx(float(ref[0]), rel=1e-12)


def test_pipeline_writes_decodable_factors_that_meet_the_constraints(wood_store, tmp_path):
    from cgstore.formats.btf_decode import decode_factors
    from cgstore.formats.store import open_dataset

    out = tmp_path / "enlarged.h5"
    messages: list[str] = []
    res = enlarge_btf(
        wood_store,
        None,
        "0,0,16,16",
        out,
        constraints="top",
        target_region="16,0,16,16",
        rank=16,
        final="qp",
        max_qp_iter=2,
        progress=messages.append,
    )
    assert res.lam == pytest.approx(paper_lambda(8, 8))
    assert any("level 3 (x1, 16x16) iteration 1" in m for m in messages)
    assert any("synthesis + QP iteration 1" in m for m in messages)
    assert messages[0] == "cropping the sample region 0,0,16,16"
    inp = res.inputs
    b = inp.constraints.images.reshape(3, -1)
    assert np.max(np.abs(inp.A @ res.Z_final.reshape(16, -1) - b)) < 1e-8
    # decoded like any btf_factors: equals decode(U_S Z~) of the stored (float32) factors
    with h5py.File(out) as f:
        g = f[res.group]
        assert g.attrs["cgstore_kind"] == "btf_factors" and int(g["rank"][0]) == 16
        params = json.loads(g.attrs["enlargement"])
    assert params["constraints"] == "top" and params["target_region"] == "16,0,16,16"
    li, vi = inp.constraints.pairs[0]
    decoded = decode_factors(out, res.group, lights=[li], views=[vi], dtype=np.float64)[0, 0]
    coded = get_color_model("yuv_log").encode(decoded, axis=0)
    ds = open_dataset(out, res.group)  # the cgstore backend decodes it into a lazy btf
    assert ds.attrs["cgstore_kind"] == "btf" and ds["reflectance"].shape == (8, 8, 3, 16, 16)
    np.testing.assert_allclose(ds["reflectance"][li, vi].values, decoded, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(coded, inp.constraints.images, atol=2e-4)
    # Eq. 11 over the stored reference equals the in-memory computation
    refl, _ = _stored(wood_store)
    ref = get_color_model("yuv_log").encode(refl[..., 0:16, 16:32], axis=2).reshape(-1, 256)
    approx = inp.sample.U @ res.Z_final.reshape(16, -1)
    e = region_rmse(
        wood_store, "btf/wood", "16,0,16,16", inp.sample.U, res.Z_final, inp.sample.color_model
    )
    assert e == pytest.approx(abrdf_rmse_columns(ref, approx), rel=1e-10)


def test_a_shared_sample_svd_gives_the_same_inputs(wood_store, inputs, tmp_path):
    again = prepare_inputs(
        wood_store,
        "btf/wood",
        "4,0,16,16",
        constraints="random10",
        target_region="16,0,16,16",
        work_dir=tmp_path,
        seed=2,
        sample=inputs.sample,
    )
    np.testing.assert_array_equal(again.A, inputs.A)
    np.testing.assert_array_equal(again.constraints.images, inputs.constraints.images)
    with pytest.raises(
        ParameterError, match="given sample SVD is 16 x 16 texels, the sample region 8 x 8"
    ):
        prepare_inputs(wood_store, None, "0,0,8,8", work_dir=tmp_path, sample=inputs.sample)


def test_several_results_are_scored_in_one_pass(wood_store, inputs):
    rng = np.random.default_rng(0)
    Zs = [inputs.Z + rng.standard_normal(inputs.Z.shape) for _ in range(2)]
    U, cm = inputs.sample.U, inputs.sample.color_model
    many = region_rmse(wood_store, "btf/wood", "4,0,16,16", U, Zs, cm, max_bytes=50_000)
    singles = [region_rmse(wood_store, "btf/wood", "4,0,16,16", U, z, cm) for z in Zs]
    np.testing.assert_allclose(many, singles, rtol=1e-12)
    assert region_rmse(wood_store, "btf/wood", "4,0,16,16", U, inputs.Z, cm) < 1e-9


def test_bias_is_the_mean_signed_error_per_channel(wood_store, inputs):
    rng = np.random.default_rng(1)
    delta = rng.standard_normal(inputs.Z.shape)
    U, cm = inputs.sample.U, inputs.sample.color_model
    err, bias = region_rmse(
        wood_store, "btf/wood", "4,0,16,16", U, inputs.Z + delta, cm, with_bias=True
    )
    shift = (U @ delta.reshape(delta.shape[0], -1)).reshape(-1, 3, 256)
    np.testing.assert_allclose(bias, shift.mean(axis=(0, 2)), atol=1e-9)
    assert err == pytest.approx(abrdf_rmse_columns(np.zeros((192, 256)), shift.reshape(192, 256)))


@pytest.mark.parametrize("method", ["merge", "empca"])
def test_out_of_core_sample_svd_matches_numpy_and_leaves_the_crop_alone(
    wood_store, tmp_path, method
):
    from cgstore.btfstore.enlarge.inputs import crop_btf, sample_svd

    crop = tmp_path / "crop.h5"
    group = crop_btf(wood_store, "btf/wood", "4,0,16,16", crop, compression="none")
    before = crop.read_bytes()
    ref = sample_svd(crop, group, 8, method="numpy")
    got = sample_svd(crop, group, 8, method=method)
    assert crop.read_bytes() == before  # factors go to crop.h5.svd.h5, not into the crop
    assert (tmp_path / "crop.h5.svd.h5").exists()
    # merge is one pass (measured 4e-4 / 1e-3 here), EM-PCA converges (3e-13 / 1e-8)
    np.testing.assert_allclose(got.S, ref.S, rtol=2e-3)
    P = got.U @ got.U.T @ ref.U  # the same rank-8 subspace
    assert np.linalg.norm(P - ref.U) / np.linalg.norm(ref.U) < 5e-3


def test_odd_region_sizes_enlarge_at_rank_24(tmp_path):
    """The issue's crash: sample 0,0,18,18, target 14,0,18,30, rank 24 (24 component images)."""
    from cgstore.btfstore import sampling
    from cgstore.btfstore.synthesis import generator
    from cgstore.btfstore.synthesis.materials import make_material

    dirs = sampling.dome1().subset(np.arange(0, 151, 19))  # 8 directions: 192 coded rows
    path = tmp_path / "odd.h5"
    generator.write_generated(path, "btf/w", make_material("wood", (30, 32), seed=1), dirs, dirs)
    res = enlarge_btf(
        path,
        None,
        "0,0,18,18",
        None,
        constraints="top",
        target_region="14,0,18,30",
        rank=24,
        max_iter=2,
        max_qp_iter=1,
        work_dir=tmp_path,
    )
    assert res.Z_final.shape == (24, 30, 18)
    assert np.isfinite(res.Z_final).all()
    b = res.inputs.constraints.images.reshape(3, -1)
    assert np.max(np.abs(res.inputs.A @ res.Z_qp.reshape(24, -1) - b)) < 1e-6


def test_the_output_is_algorithm_1s_r_prime_the_last_synthesis(wood_store, tmp_path):
    """Algorithm 1: "Sigma V <- Remove constraint information from R'; return Sigma V"."""
    import dataclasses

    from cgstore.btfstore.enlarge.pipeline import factors_dataset

    res = enlarge_btf(
        wood_store,
        None,
        "0,0,16,16",
        tmp_path / "out.h5",
        target_region="16,0,16,16",
        rank=12,
        max_qp_iter=3,
        statistics="subset",
        max_iter=2,
    )
    alt = res.alternation
    assert res.final == "synthesis" and res.Z_final is alt.Z_last_synthesis
    with h5py.File(tmp_path / "out.h5") as f:
        g = f[res.group]
        stored = np.asarray(g["S"][0], np.float64)[:, None, None] * np.asarray(g["V"][0])
    np.testing.assert_allclose(stored, alt.Z_last_synthesis, rtol=1e-5, atol=1e-5)
    # R' does not meet the constraints exactly; the last QP does
    b = res.inputs.constraints.images.reshape(3, -1)
    r_prime = np.max(np.abs(res.inputs.A @ alt.Z_last_synthesis.reshape(12, -1) - b))
    assert res.final_residual() == pytest.approx(r_prime) and r_prime > 1e-4
    qp = dataclasses.replace(res, final="qp")
    assert qp.final_residual() < 1e-8 and qp.Z_final is alt.Z
    assert json.loads(factors_dataset(qp).attrs["enlargement"])["final"] == "qp"
    # the gap R - R' the loop drives down ("while R != R'"), one per iteration
    assert len(alt.gaps) == len(alt.changes) >= 1
    last = np.linalg.norm(alt.Z - alt.Z_last_synthesis) / np.linalg.norm(alt.Z)
    assert alt.gaps[-1] == pytest.approx(last)
    with pytest.raises(ParameterError, match="unknown final result 'last'; choose synthesis|qp"):
        enlarge_btf(wood_store, None, "0,0,16,16", final="last")

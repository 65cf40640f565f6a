"""Reconstruction: exact in the basis span, btf and btf_factors outputs, blocks, Dask, errors."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.factorize.merge import EigenModel
from cgstore.btfstore.sparse.linear_models import LinearModel
from cgstore.btfstore.sparse.reconstruct import (
    ArrayMeasurement,
    make_reconstructor,
    reconstruct,
    reconstruct_rows,
    stored_measurement,
)
from cgstore.btfstore.sparse.sampling_plans import plan_for_model, pmap_plan
from cgstore.formats import store
from cgstore.formats.color_models import get_color_model
from cgstore.formats.schemas import btf
from sparse_helpers import orthonormal


def _synthetic(tmp_path, sampling, p, ny=7, nx=6, k=5, seed=0):
    """A model of known bases and a stored linear-RGB BTF whose coded values lie in their span."""
    rng = np.random.default_rng(seed)
    n_dir = len(sampling) ** 2
    cm = get_color_model("yuv_log")
    abrdf = [orthonormal(n_dir, k, seed=seed + c) for c in range(3)]
    coded = np.empty((n_dir, 3, ny, nx))
    for c in range(3):
        C = rng.standard_normal((k, ny * nx)) * (3.0 if c == 0 else 0.05)
        coded[:, c] = (abrdf[c] @ C).reshape(n_dir, ny, nx)
    linear = cm.decode(coded, axis=1).reshape(len(sampling), len(sampling), 3, ny, nx)
    path = tmp_path / "syn.h5"
    ds = btf.from_numpy(
        linear.astype(np.float32), sampling.theta, sampling.phi, sampling.theta, sampling.phi
    )
    with store.create(path, overwrite=True) as st:
        st.write_dataset("btf/syn", ds)
    # ABTF basis of data in an ABRDF span: V (x) I_{p^2} (rows (direction, texel))
    bases = [np.kron(V, np.eye(p * p)) if p > 1 else V for V in abrdf]
    model = LinearModel(
        cluster="syn",
        patch_size=p,
        channels=["logY", "U/Y", "V/Y"],
        bases=[EigenModel(U, np.ones(U.shape[1]), 0, 0.0) for U in bases],
        training=["syn"],
        color_model=cm.config(),
        light_theta=sampling.theta,
        light_phi=sampling.phi,
        view_theta=sampling.theta,
        view_phi=sampling.phi,
    )
    stored = store.open_dataset(path, "btf/syn")
    truth = np.asarray(stored.reflectance.values, np.float64)
    stored.close()
    return model, path, truth


@pytest.mark.parametrize("p", [1, 3])
def test_exact_when_data_lies_in_the_basis_span(tmp_path, tiny_sampling, p):
    model, path, truth = _synthetic(tmp_path, tiny_sampling, p)
    plan = plan_for_model(model, 12, steps=200, seed=0)
    model.plan = plan
    meas = stored_measurement(path, "btf/syn", model, plan)
    out = tmp_path / "rec.h5"
    report = reconstruct(model, meas, out, rows_per_block=2)
    assert report.samples == 12 and report.patch_size == p
    assert max(report.residual) < 1e-5  # the measurement is consistent with the basis
    assert report.kappa == pytest.approx(plan.kappa, rel=1e-6)
    rec = store.open_dataset(out, report.group)
    assert rec.attrs["color_space"] == "linear_rgb"
    got = np.asarray(rec.reflectance.values, np.float64)
    rec.close()
    np.testing.assert_allclose(got, truth, rtol=2e-4, atol=1e-6)


@pytest.mark.parametrize("p", [1, 3])
def test_factors_output_decodes_to_the_coded_btf(tmp_path, tiny_db, tiny_models, p):
    model = tiny_models[p]
    model = LinearModel(**{**model.__dict__, "plan": plan_for_model(model, 45, steps=50)})
    _, test = tiny_db.split(1)
    entry = test.cluster("leather")[0]
    meas = stored_measurement(entry.path, entry.group, model, model.plan)
    out = tmp_path / "r.h5"
    coded_rep = reconstruct(model, meas, out, "btf/coded", decode=False, rows_per_block=3)
    fac_rep = reconstruct(model, meas, out, "btf_factors/r", output="btf_factors")
    assert fac_rep.kappa == coded_rep.kappa
    coded = store.open_dataset(out, "btf/coded")
    assert coded.attrs["color_space"] == "yuv_log" and "color_model" in coded.attrs
    ref = np.asarray(coded.reflectance.values, np.float64)
    coded.close()
    import h5py

    with h5py.File(out, "r") as f:
        g = f["btf_factors/r"]
        U, S, V, rank = g["U"][...], g["S"][...], g["V"][...], g["rank"][...]
    nl, nv, nc, ny, nx = ref.shape
    for c in range(nc):
        k = int(rank[c])
        B = (U[c, :, :k] * S[c, :k]) @ V[c, :k].reshape(k, -1)
        np.testing.assert_allclose(B.reshape(nl, nv, ny, nx), ref[:, :, c], rtol=1e-4, atol=1e-4)
    assert int(rank[0]) == model.ranks[0] * p * p


def test_block_size_does_not_change_the_result(tiny_db, tiny_models):
    _, test = tiny_db.split(1)
    entry = test.cluster("wood")[0]
    model = tiny_models[3]
    plan = plan_for_model(model, 20, steps=50)
    recon = make_reconstructor(model, plan)
    meas = stored_measurement(entry.path, entry.group, model, plan)
    whole = reconstruct_rows(meas, recon, 0, 8)
    parts = np.concatenate([reconstruct_rows(meas, recon, y, min(8, y + 3)) for y in (0, 3, 6)], 3)
    np.testing.assert_allclose(parts, whole, rtol=1e-6)
    # the same images handed over in memory give the same result
    linear = get_color_model("yuv_log").decode(meas.read(0, 8), axis=1)
    mem = reconstruct_rows(ArrayMeasurement(linear, model.color_model), recon, 0, 8)
    np.testing.assert_allclose(mem, whole, rtol=1e-5, atol=1e-6)


def test_measurement_must_hold_the_planned_directions(tmp_path, tiny_db, tiny_models):
    from cgstore.btfstore.sampling import dome1
    from cgstore.btfstore.synthesis.database import generate_database
    from cgstore.formats.errors import ParameterError

    model = tiny_models[1]
    plan = pmap_plan(model.light_theta, model.light_phi, model.view_theta, model.view_phi)
    other = dome1().subset([1, 2, 4, 5])
    db = generate_database(tmp_path / "o.h5", ["wood"], 1, other, other, size=4)
    with pytest.raises(ParameterError, match="is not measured"):
        stored_measurement(db.entries[0].path, db.entries[0].group, model, plan)


def test_dask_local_cluster_matches_in_process(tmp_path, tiny_db, tiny_models):
    from distributed import Client, LocalCluster

    model = tiny_models[3]
    plan = plan_for_model(model, 20, steps=50)
    _, test = tiny_db.split(1)
    entry = test.cluster("leather")[0]
    meas = stored_measurement(entry.path, entry.group, model, plan)
    a = reconstruct(model, meas, tmp_path / "a.h5", plan=plan, rows_per_block=3)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False) as cluster:
        with Client(cluster) as client:
            b = reconstruct(
                model, meas, tmp_path / "b.h5", plan=plan, rows_per_block=3, scheduler=client
            )
    assert a.residual == pytest.approx(b.residual, rel=1e-9)
    ra = store.open_dataset(a.output, a.group).reflectance.values
    rb = store.open_dataset(b.output, b.group).reflectance.values
    np.testing.assert_array_equal(ra, rb)


def test_error_functions_against_in_memory_references(tiny_db, tiny_models):
    from cgstore.btfstore.factorize.matrix import BTFMatrix
    from cgstore.btfstore.sparse.accuracy import model_projection_error, reconstruction_error
    from cgstore.btfstore.sparse.patches import PatchGrid, blend_patches, extract_patches

    _, test = tiny_db.split(1)
    entry = test.cluster("leather")[0]
    for p, model in tiny_models.items():
        B = BTFMatrix(entry.path, entry.group, channels=(0,), color_model=model.color_model)
        data = B.read(0, 8)  # (n_dir, 64) log Y
        U = model.basis(0)
        images = data.reshape(-1, 8, 8)
        if p == 1:
            proj = U @ (U.T @ data)
        else:
            g = PatchGrid(8, 8, p, 1)
            proj = blend_patches(U @ (U.T @ extract_patches(images, g)), g).reshape(data.shape)
        ref = np.linalg.norm(proj - data) / np.linalg.norm(data)
        assert model_projection_error(model, entry.path, entry.group) == pytest.approx(ref, 1e-10)
        plan = plan_for_model(model, 45, steps=50, seed=2)
        d = plan.direction_index(model.n_view)
        MU = U.reshape(model.n_directions, p * p, -1)[d].reshape(-1, U.shape[1])
        if p == 1:
            est = U @ np.linalg.lstsq(MU, data[d], rcond=None)[0]
        else:
            g = PatchGrid(8, 8, p, 1)
            cols = extract_patches(images[d], g)
            est = blend_patches(U @ np.linalg.lstsq(MU, cols, rcond=None)[0], g)
            est = est.reshape(data.shape)
        ref = np.linalg.norm(est - data) / np.linalg.norm(data)
        got = reconstruction_error(model, entry.path, entry.group, plan=plan)
        assert got == pytest.approx(ref, rel=1e-5)
        assert got >= model_projection_error(model, entry.path, entry.group) * (1 - 1e-9)


def test_measurement_of_only_the_planned_images(tmp_path, tiny_db, tiny_models):
    """A btf holding just the pmap7 lights x views (the images taken) reconstructs the same."""
    model = tiny_models[3]
    plan = pmap_plan(model.light_theta, model.light_phi, model.view_theta, model.view_phi)
    plan.kappa = [0.0]
    _, test = tiny_db.split(1)
    entry = test.cluster("wood")[0]
    full = stored_measurement(entry.path, entry.group, model, plan)
    li, vi = np.unique(plan.light), np.unique(plan.view)
    ds = store.open_dataset(entry.path, entry.group)
    sparse = btf.from_numpy(
        np.asarray(ds.reflectance.values[li][:, vi]),
        ds.light_theta.values[li],
        ds.light_phi.values[li],
        ds.view_theta.values[vi],
        ds.view_phi.values[vi],
    )
    ds.close()
    with store.create(tmp_path / "sparse.h5") as st:
        st.write_dataset("btf/taken", sparse)
    meas = stored_measurement(tmp_path / "sparse.h5", None, model, plan)
    assert len(set(meas.light)) == li.size and max(meas.light) < li.size
    np.testing.assert_array_equal(meas.read(0, 8), full.read(0, 8))
    a = reconstruct(model, meas, tmp_path / "a.h5", plan=plan)
    b = reconstruct(model, full, tmp_path / "b.h5", plan=plan)
    assert a.residual == pytest.approx(b.residual, rel=1e-12)

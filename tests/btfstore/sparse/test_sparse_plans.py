"""Sampling plans: Kronecker kappa, Algorithm 1, devices, the pmap7 baseline, storage and export."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from cgstore.btfstore.sampling import dome1
from cgstore.btfstore.sparse.sampling_plans import (
    Plan,
    kappa_exact,
    measured_rows,
    minimum_samples,
    model_kappa,
    optimise_plan,
    parabolic_map_directions,
    plan_for_model,
    plan_kappa,
    pmap_plan,
)
from cgstore.formats.errors import ParameterError
from sparse_helpers import orthonormal


def test_kronecker_kappa_equals_materialised():
    n_dir, p, k = 12, 2, 10
    U = orthonormal(n_dir * p * p, k, seed=4)
    dirs = np.array([0, 2, 3, 5, 7, 11])
    M = np.zeros((dirs.size, n_dir))
    M[np.arange(dirs.size), dirs] = 1.0
    # rows stack (direction, patch texel): the measurement is M (x) I_{p^2}
    explicit = np.kron(M, np.eye(p * p)) @ U
    np.testing.assert_array_equal(measured_rows(U, dirs, p), explicit)
    s = np.linalg.svd(explicit, compute_uv=False)
    assert plan_kappa(U, dirs, p) == pytest.approx(s[0] / s[-1], rel=1e-12)
    assert np.linalg.cond(explicit) == pytest.approx(plan_kappa(U, dirs, p), rel=1e-10)


@pytest.mark.parametrize("p", [1, 2])
def test_algorithm1_never_increases_kappa(p):
    n_light = n_view = 6
    U = orthonormal(n_light * n_view * p * p, 8, seed=5)
    plan = optimise_plan(
        U, 8 if p == 1 else 4, n_light=n_light, n_view=n_view, patch_size=p, steps=400, seed=2
    )
    r = plan.report
    kappas = [k for _, k in r.history]
    assert all(b <= a * (1 + 1e-9) for a, b in zip(kappas, kappas[1:], strict=False))
    assert r.final_kappa <= r.initial_kappa
    assert r.final_kappa < 0.7 * r.initial_kappa  # a real improvement on a random start
    # the reported kappa is the exact one of the returned plan
    d = plan.direction_index(n_view)
    assert np.unique(d).size == d.size
    assert plan.kappa[0] == pytest.approx(plan_kappa(U, d, p), rel=1e-9)
    assert r.steps <= r.budget and r.accepted <= r.steps


def test_convergence_report_stops_early():
    U = orthonormal(25, 3, seed=6)
    plan = optimise_plan(U, 24, n_light=5, n_view=5, steps=5000, patience=50, seed=0)
    assert plan.report.converged and plan.report.steps < 5000


def test_too_few_samples_names_the_minimum():
    U = orthonormal(36 * 9, 20, seed=1)
    assert minimum_samples(20, 3) == 3
    with pytest.raises(ParameterError, match=r"minimum is ceil\(20 / 3\^2\) = 3 samples"):
        optimise_plan(U, 2, n_light=6, n_view=6, patch_size=3)
    with pytest.raises(ParameterError, match="minimum is ceil"):
        optimise_plan(orthonormal(36, 20), 19, n_light=6, n_view=6)


def test_dome_plan_chooses_whole_views():
    U = orthonormal(36, 6, seed=7)
    plan = optimise_plan(
        U, 10, n_light=6, n_view=6, device="dome", unit="view", lights=[0, 2, 4], steps=200
    )
    views = np.unique(plan.view)
    assert views.size == 4 and plan.n_samples == 12 and plan.shots == 4 and plan.unit == "view"
    for v in views:
        assert sorted(plan.light[plan.view == v].tolist()) == [0, 2, 4]
    assert np.isclose(plan.kappa[0], np.linalg.cond(U[plan.direction_index(6)]))


@pytest.mark.parametrize("views", [None, [1, 3, 4, 5]])
def test_dome_plan_chooses_whole_lights_by_default(views):
    """A flash is seen by every camera at once: the unit is a light with all (given) views."""
    U = orthonormal(6 * 7, 8, seed=8)
    plan = optimise_plan(U, 9, n_light=6, n_view=7, device="dome", views=views, steps=300)
    cams = list(range(7)) if views is None else views
    lights = np.unique(plan.light)
    assert plan.unit == "light" and plan.shots == lights.size == -(-9 // len(cams))
    assert plan.n_samples == lights.size * len(cams)
    for li in lights:
        assert sorted(plan.view[plan.light == li].tolist()) == cams
    # the reported kappa is that of the selected rows of U
    assert np.isclose(plan.kappa[0], np.linalg.cond(U[plan.direction_index(7)]), rtol=1e-10)
    assert plan.report.final_kappa <= plan.report.initial_kappa


def test_dome_unit_options_are_checked():
    U = orthonormal(36, 4)
    with pytest.raises(ParameterError, match="unknown acquisition unit 'camera'"):
        optimise_plan(U, 12, n_light=6, n_view=6, device="dome", unit="camera")
    with pytest.raises(ParameterError, match="use views="):
        optimise_plan(U, 12, n_light=6, n_view=6, device="dome", lights=[0, 1])


def _joint_algorithm1(bases, n_samples, n_light, n_view, steps, seed):
    """Algorithm 1 on max_c kappa(M U_c) with numpy's cond, drawing as optimise_plan does."""
    rng = np.random.default_rng(seed)
    n_dir = n_light * n_view
    chosen = rng.choice(n_dir, size=n_samples, replace=False)

    def score(c):
        return max(np.linalg.cond(U[np.sort(c)]) for U in bases)

    best = score(chosen)
    for _ in range(steps):
        i = int(rng.integers(n_samples))
        new = int(rng.integers(n_dir))
        while new in chosen:
            new = int(rng.integers(n_dir))
        trial = chosen.copy()
        trial[i] = new
        s = score(trial)
        if s <= best:
            chosen, best = trial, s
    return np.sort(chosen), best


@pytest.mark.parametrize("method", ["dense", "spectral"])
def test_joint_conditioning_minimises_the_worst_channel_as_numpy_does(method):
    bases = [orthonormal(8 * 8, k, seed=s) for k, s in ((10, 11), (6, 12), (6, 13))]
    plan = optimise_plan(
        bases, 14, n_light=8, n_view=8, steps=120, seed=5, patience=10**6, kappa_method=method
    )
    ref, ref_kappa = _joint_algorithm1(bases, 14, 8, 8, 120, 5)
    np.testing.assert_array_equal(np.sort(plan.direction_index(8)), ref)
    assert plan.condition == "max"
    assert np.isclose(plan.report.final_kappa, ref_kappa, rtol=1e-9)
    # the joint plan's worst channel is no worse than that of a plan conditioned on one channel
    one = optimise_plan(bases[0], 14, n_light=8, n_view=8, steps=120, seed=5, patience=10**6)
    worst_one = max(np.linalg.cond(U[one.direction_index(8)]) for U in bases)
    assert plan.report.final_kappa <= worst_one


def test_pmap7_has_37_directions_and_1369_samples_on_dome1():
    theta, phi = parabolic_map_directions(7)
    assert theta.size == 37
    assert np.all(theta <= np.pi / 2 + 1e-12)
    # the map's centre cell is the normal; the map is symmetric under phi -> phi + pi
    assert np.isclose(theta.min(), 0.0)
    s = dome1()
    plan = pmap_plan(s.theta, s.phi, s.theta, s.phi)
    assert plan.n_samples == 1369 and plan.device == "pmap7"
    assert np.unique(plan.light).size == 37


def test_bad_device():
    with pytest.raises(ParameterError, match="unknown device 'kaleidoscope'"):
        optimise_plan(orthonormal(36, 3), 4, n_light=6, n_view=6, device="kaleidoscope")


def test_plan_on_model_storage_export_and_cross_cluster(tiny_db, tiny_models, tmp_path):
    from cgstore.btfstore.sparse.linear_models import fit_cluster, read_model, write_model

    model = tiny_models[1]
    plan = plan_for_model(model, 45, device="free", steps=300, seed=3)
    assert len(plan.kappa) == 3 and all(np.isfinite(plan.kappa))
    model.plan = plan
    path = tmp_path / "planned.h5"
    write_model(path, model)
    back = read_model(path)
    np.testing.assert_array_equal(back.plan.light, plan.light)
    np.testing.assert_array_equal(back.plan.view, plan.view)
    assert back.plan.kappa == pytest.approx(plan.kappa)
    assert back.plan.report.steps == plan.report.steps
    model.plan = None
    # the basis group itself records the condition number (schema attribute)
    from cgstore.formats import store

    ds = store.open_dataset(path, "btf_basis/leather/logY")
    assert float(ds.attrs["condition_number"]) == pytest.approx(plan.kappa[0])
    assert ds.sample_row.size == 45
    ds.close()
    csv_path = tmp_path / "plan.csv"
    plan.export_angles(csv_path, model)
    rows = list(csv.DictReader(open(csv_path)))
    assert len(rows) == 45
    li = int(rows[0]["light"])
    assert float(rows[0]["theta_l_deg"]) == pytest.approx(
        np.degrees(model.light_theta[li]), abs=1e-5
    )
    # cross-cluster: the leather plan evaluated on the wood cluster's basis
    train, _ = tiny_db.split(1)
    wood = fit_cluster(train.cluster("wood"), patch_size=1, rank=40, material_ranks=[30, 15, 15])
    cross = model_kappa(wood, plan)
    d = plan.direction_index(wood.n_view)
    assert cross[0] == pytest.approx(kappa_exact(wood.basis(0)[d]), rel=1e-10)
    assert cross[0] != pytest.approx(plan.kappa[0], rel=1e-3)


def test_plan_indices_must_match():
    with pytest.raises(ParameterError, match="light indices"):
        Plan([0, 1], [0])


def test_algorithm1_can_start_from_the_pmap7_baseline(tiny_models):
    model = tiny_models[1]
    pm = plan_for_model(model, device="pmap7")
    opt = plan_for_model(model, pm.n_samples, steps=200, seed=0, init=pm)
    assert opt.n_samples == pm.n_samples
    assert opt.report.initial_kappa == pytest.approx(pm.kappa[0], rel=1e-9)
    assert opt.kappa[0] <= pm.kappa[0]
    with pytest.raises(ParameterError, match="only supported for the free device"):
        plan_for_model(model, pm.n_samples, device="dome", init=pm)


def test_plan_progress_events_follow_the_progress_protocol():
    """One Progress type: events are their message, with advance/total/value for bars."""
    from cgstore.formats.progress import ProgressEvent

    events: list[ProgressEvent] = []
    U = orthonormal(36, 6, seed=3)
    plan = optimise_plan(U, 8, n_light=6, n_view=6, steps=200, seed=1, progress=events.append)
    assert [e.advance for e in events] == [50, 50, 50, 50]
    assert all(isinstance(e, str) and e.startswith("step ") and e.total == 200 for e in events)
    kappas = [e.value for e in events]
    assert kappas == sorted(kappas, reverse=True)  # kappa never rises along accepted swaps
    assert kappas[-1] == pytest.approx(plan.report.history[-1][1])


def test_per_channel_kappa_and_joint_conditioning_on_a_model(tiny_models, tmp_path):
    """Every channel's kappa is reported and stored; --condition max bounds the worst one."""
    from cgstore.btfstore.sparse.linear_models import read_model, write_model

    model = tiny_models[3]  # p = 3, 8 vectors per channel, 10 x 10 directions
    by_y = plan_for_model(model, 2, device="dome", steps=40, seed=2)
    joint = plan_for_model(model, 2, device="dome", condition="max", steps=40, seed=2)
    assert by_y.condition == "logY" and joint.condition == "max"
    for plan in (by_y, joint):
        d = plan.direction_index(model.n_view)
        cond = [np.linalg.cond(measured_rows(model.basis(c), d, 3)) for c in range(3)]
        np.testing.assert_allclose(plan.kappa, cond, rtol=1e-9)
        assert plan.unit == "light" and plan.shots == 1 and plan.n_samples == 10
    assert max(joint.kappa) <= max(by_y.kappa)
    model.plan = joint
    write_model(tmp_path / "p.h5", model, prefix="btf_basis/j")
    model.plan = None
    back = read_model(tmp_path / "p.h5").plan
    assert (back.unit, back.condition, back.shots) == ("light", "max", 1)
    assert back.report.final_kappa == pytest.approx(max(joint.kappa))
    assert back.kappa == pytest.approx(joint.kappa)
    with pytest.raises(ParameterError, match="unknown --condition 'Y'; use one of logY, U/Y"):
        plan_for_model(model, 2, condition="Y")

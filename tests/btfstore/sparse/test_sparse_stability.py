"""Numerical stability of the sparse reconstruction (the issue's list)."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.sparse.reconstruct import (
    ArrayMeasurement,
    lstsq,
    make_reconstructor,
    pseudo_inverse,
    reconstruct_rows,
    stored_measurement,
)
from cgstore.btfstore.sparse.sampling_plans import Plan, optimise_plan, plan_for_model
from cgstore.formats.errors import NumericalError, ParameterError
from sparse_helpers import orthonormal


def test_duplicated_plan_rows_are_reported(tiny_models):
    model = tiny_models[1]
    plan = plan_for_model(model, 45, steps=50, seed=0)
    dup = Plan(np.r_[plan.light, plan.light[:1]], np.r_[plan.view, plan.view[:1]])
    with pytest.raises(NumericalError, match=r"more than once, e.g. \[\("):
        make_reconstructor(model, dup)


def test_nearly_collinear_rows_are_reported_not_solved():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((30, 6))
    A[7] = A[3] + 1e-11 * rng.standard_normal(6)  # direction 7 ~ direction 3
    U, _ = np.linalg.qr(A)
    rows = U[[0, 3, 7, 10, 12, 20]]
    with pytest.raises(NumericalError, match=r"kappa = .* exceeds 1e\+08: the plan has duplicated"):
        pseudo_inverse(rows)
    with pytest.raises(NumericalError, match="nearly collinear"):
        lstsq(rows, np.ones((6, 1)))
    # the optimiser starting from that set moves away from it
    plan = optimise_plan(U, 6, n_light=5, n_view=6, steps=300, seed=1)
    assert plan.report.final_kappa < 1e3


def test_too_few_samples_gives_the_minimum(tiny_models):
    model = tiny_models[3]  # 8 eigen-ABTFs, p = 3: at least ceil(8 / 9) = 1 sample
    k = model.ranks[0]
    assert k == 8
    with pytest.raises(ParameterError, match=r"minimum is ceil\(40 / 1\^2\) = 40 samples"):
        make_reconstructor(tiny_models[1], Plan(np.arange(10) % 10, np.arange(10) // 10))
    with pytest.raises(ParameterError, match="plan indices exceed"):
        make_reconstructor(model, Plan([10], [0]))


def test_float32_and_float64_agree(tiny_db, tiny_models):
    # stated tolerance: 1e-4 relative (float32 products, float64 solve)
    _, test = tiny_db.split(1)
    entry = test.cluster("leather")[0]
    for p, model in tiny_models.items():
        plan = plan_for_model(model, 45, steps=100, seed=0)
        meas = stored_measurement(entry.path, entry.group, model, plan)
        r64 = make_reconstructor(model, plan)
        r32 = make_reconstructor(model, plan, dtype=np.float32)
        a = reconstruct_rows(meas, r64, 0, 8, decode=False).astype(np.float64)
        b = reconstruct_rows(meas, r32, 0, 8, decode=False).astype(np.float64)
        assert np.linalg.norm(a - b) / np.linalg.norm(a) < 1e-4, p
        assert r32.P[0].dtype == np.float32


def test_shot_noise_degrades_smoothly_within_the_bound(tiny_db, tiny_models):
    """||recon(noisy) - recon(clean)||_F <= p ||coded noise||_F / s_min(M U), per channel."""
    from cgstore.formats.color_models import color_model_from_config

    _, test = tiny_db.split(1)
    entry = test.cluster("leather")[0]
    rng = np.random.default_rng(5)
    for p, model in tiny_models.items():
        plan = plan_for_model(model, 45, steps=100, seed=1)
        recon = make_reconstructor(model, plan)
        cm = color_model_from_config(model.color_model)
        coded = stored_measurement(entry.path, entry.group, model, plan).read(0, 8)
        linear = cm.decode(coded, axis=1)
        z = rng.standard_normal(linear.shape)
        clean = reconstruct_rows(ArrayMeasurement(coded, None), recon, 0, 8, decode=False)
        deltas = []
        for photons in (1e6, 1e5, 1e4, 1e3):  # photons per unit reflectance
            noisy_lin = linear + np.sqrt(np.maximum(linear, 0) / photons) * z
            noisy = cm.encode(noisy_lin, axis=1)
            rec = reconstruct_rows(ArrayMeasurement(noisy, None), recon, 0, 8, decode=False)
            per_channel = []
            for c in range(3):
                d = np.linalg.norm(rec[:, :, c].astype(np.float64) - clean[:, :, c])
                s_min = np.linalg.svd(_mu(model, plan, c), compute_uv=False)[-1]
                bound = p * np.linalg.norm(noisy[:, c] - coded[:, c]) / s_min
                assert d <= bound * (1 + 1e-4) + 1e-4, (p, photons, c)
                per_channel.append(d)
            deltas.append(per_channel[0])
        assert all(b >= a for a, b in zip(deltas, deltas[1:], strict=False)), deltas
        assert deltas[0] < 0.05 * deltas[-1] + 1e-3  # small noise, small change


def _mu(model, plan, c):
    from cgstore.btfstore.sparse.sampling_plans import measured_rows

    return measured_rows(model.basis(c), plan.direction_index(model.n_view), model.patch_size)


def test_lstsq_matches_numpy():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((40, 12))
    B = rng.standard_normal((40, 5))
    r = lstsq(A, B, rcond=1e-12)
    ref, res, rank, s = np.linalg.lstsq(A, B, rcond=1e-12)
    np.testing.assert_allclose(r.X, ref, rtol=1e-10, atol=1e-12)
    assert r.rank == rank == 12
    assert r.kappa == pytest.approx(s[0] / s[-1], rel=1e-12)
    assert r.residual == pytest.approx(np.sqrt(res.sum()) / np.linalg.norm(B), rel=1e-10)
    P, kappa, _ = pseudo_inverse(A)
    np.testing.assert_allclose(P, np.linalg.pinv(A), rtol=1e-9, atol=1e-12)


def test_explicit_rcond_drops_small_singular_values_like_numpy():
    U = orthonormal(30, 6, seed=2)
    A = U * np.array([1, 1, 1, 1, 1e-6, 1e-7])[None, :]
    B = np.random.default_rng(1).standard_normal((30, 2))
    r = lstsq(A, B, rcond=1e-5, max_kappa=np.inf)
    ref, _, rank, _ = np.linalg.lstsq(A, B, rcond=1e-5)
    assert r.rank == rank == 4
    np.testing.assert_allclose(r.X, ref, atol=1e-9)
    assert r.kappa == pytest.approx(1e7, rel=1e-6)


def test_a_reconstruction_that_overflows_float32_is_refused_with_its_location():
    """A log-Y reconstruction far outside the data decodes to > float32 max: a clear error."""
    from cgstore.btfstore.sparse.reconstruct import (
        ArrayMeasurement,
        Reconstructor,
        reconstruct_rows,
    )
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.errors import NumericalError

    config = get_color_model("yuv_log").config()
    n_dir, ns, k = 4, 3, 2
    U = np.ones((n_dir, k))
    U[3] = 400.0  # direction 3 (light 1, view 1) extrapolates to log Y ~ 400
    P = np.full((k, ns), 1.0 / (k * ns))
    recon = Reconstructor([U, U * 0, U * 0], [P, P, P], 1, 2, 2, [1.0, 1.0, 1.0], [k] * 3, config)
    images = np.full((ns, 3, 2, 2), np.e)  # linear RGB, log Y ~ 1
    meas = ArrayMeasurement(images, config)
    with pytest.raises(NumericalError, match=r"light 1, view 1, channel \d.*kappa"):
        reconstruct_rows(meas, recon, 0, 2)
    coded = reconstruct_rows(meas, recon, 0, 2, decode=False)  # the coded values are finite
    assert np.isfinite(coded).all() and coded[1, 1, 0].min() > 300

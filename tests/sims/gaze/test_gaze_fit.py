"""Fitting: known parameters recovered from generated noisy curves; the real trial's head pitch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cgstore.formats.readers.c3d import read_c3d_trial
from cgstore.sims.gaze import fit, model, pipeline
from cgstore.sims.gaze.model import Character, Cycles, Obstacle
from gaze_sim_helpers import PIG


def _noisy(gen: model.Generated, sigma_deg: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = math.radians(sigma_deg)
    return gen.head_pitch + rng.normal(0, s, gen.time_s.size), gen.eye_pitch + rng.normal(
        0, s, gen.time_s.size
    )


def test_fit_recovers_known_parameters_from_noisy_curves():
    ch = Character(alpha=2.0, sigma_h_s=0.07, sigma_e_s=0.05, t_e_s=0.04)
    gen = model.generate_scene("walking", [Obstacle((7.0, 0.0, 0.0))], ch, fps=120.0)
    head, eye = _noisy(gen, 0.2, seed=1)
    attended = gen.head_peak != 0
    cyc = Cycles(gen.cycles.start[attended], gen.cycles.end[attended])
    res = fit.fit_trial(gen.time_s, head, cyc, t_eye=gen.time_s, eye=eye)
    tab = res.table()
    col = {n: i for i, n in enumerate(res.names)}
    strong = gen.head_peak[attended] > math.radians(4)  # well above the noise
    assert strong.sum() >= 4
    np.testing.assert_allclose(
        tab[strong, col["theta_hmax"]], gen.head_peak[attended][strong], rtol=0.06
    )
    np.testing.assert_allclose(tab[strong, col["alpha"]], 2.0, rtol=0.15)
    np.testing.assert_allclose(tab[strong, col["sigma_h"]], 0.07, rtol=0.1)
    np.testing.assert_allclose(tab[strong, col["sigma_e"]], 0.05, rtol=0.15)
    np.testing.assert_allclose(tab[strong, col["t_e"]], 0.04, atol=0.01)
    np.testing.assert_allclose(tab[strong, col["mu"]], gen.scene.step_time_s / 2, atol=0.01)
    # residuals at the noise level (0.2 deg), never much above
    assert np.all(res.rmse_head_deg < 0.3) and np.all(res.rmse_eye_deg < 0.3)
    assert np.all(res.rmse_head_deg > 0.1)


def test_fit_per_stride_with_two_peaks():
    ch = Character(alpha=1.5, sigma_h_s=0.08, sigma_e_s=0.06, t_e_s=0.02)
    gen = model.generate_scene("walking", [Obstacle((9.0, 0.0, 0.0))], ch, fps=100.0)
    head, eye = _noisy(gen, 0.1, seed=2)
    s = gen.cycles.start
    strides = Cycles(s[0:12:2], s[0:12:2] + 2 * gen.scene.step_time_s, n_peaks=2, kind="stride")
    res = fit.fit_trial(gen.time_s, head, strides, t_eye=gen.time_s, eye=eye)
    tab = res.table()
    assert res.names[:2] == ["theta_hmax", "theta_hmax_2"]
    np.testing.assert_allclose(tab[:, 0], gen.head_peak[0:12:2], rtol=0.08)
    np.testing.assert_allclose(tab[:, 1], gen.head_peak[1:12:2], rtol=0.08)
    assert np.all(res.rmse_head_deg < 0.2)


def test_geometry_gives_view_angle_and_beta():
    ch = Character(alpha=1.5, sigma_h_s=0.08, sigma_e_s=0.06, t_e_s=0.0, beta_m_per_rad=25.0)
    gen = model.generate_scene("walking", [Obstacle((6.0, 0.0, 0.0))], ch, fps=200.0)
    on = (gen.head_peak != 0) & (gen.head_peak > math.radians(3))
    cyc = Cycles(gen.cycles.start[on], gen.cycles.end[on])
    geo = {"theta_g": gen.theta_g[on], "distance": gen.distance_m[on]}
    res = fit.fit_trial(
        gen.time_s, gen.head_pitch, cyc, t_eye=gen.time_s, eye=gen.eye_pitch, geometry=geo
    )
    tab = res.table()
    beta = tab[:, res.names.index("beta")]
    np.testing.assert_allclose(beta, 25.0, rtol=0.05)


def test_real_trial_head_pitch_fit_reports_rmse():
    ds = read_c3d_trial(PIG)
    fitted, res = pipeline.fit_dataset(ds)
    assert fitted.attrs["fit_cycle_source"] == "events" and res.cycles.start.size == 6
    head = fitted.head_pitch.values.astype(float)
    t = fitted.time_mocap.values
    for k, (t0, t1) in enumerate(zip(res.cycles.start, res.cycles.end, strict=True)):
        sel = (t >= t0) & (t <= t1) & np.isfinite(head)
        spread = math.degrees(np.std(head[sel]))
        # the model explains the cycle better than its mean (and well under a degree)
        assert res.rmse_head_deg[k] < min(1.0, spread)
    np.testing.assert_allclose(fitted.fit_rmse_head.values, res.rmse_head_deg)
    assert fitted.fit_parameter.dims == ("cycle", "parameter")
    assert np.isnan(fitted.fit_rmse_eye.values).all()  # no eye recording in this trial
    model_curve = fitted.model_head_pitch.values
    inside = (t >= res.cycles.start[0]) & (t <= res.cycles.end[-1])
    assert np.isfinite(model_curve[inside]).all() and np.isnan(model_curve[~inside]).all()


def test_fit_skips_cycles_without_data():
    t = np.linspace(0, 1, 101)
    head = np.where(t < 0.5, 0.1 * np.exp(-((t - 0.25) ** 2) / 0.005), np.nan)
    res = fit.fit_trial(t, head, Cycles(np.array([0.0, 0.5]), np.array([0.5, 1.0])))
    assert res.fits[1].message == "too few head samples"
    assert np.isnan(res.table()[1]).all() and res.fits[0].rmse_head_deg < 1e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_fit_matches_independent_curve_fit_for_a_gaussian(seed):
    """A single clean Gaussian: our bounded fit and scipy's curve_fit agree."""
    from scipy.optimize import curve_fit

    rng = np.random.default_rng(seed)
    t = np.linspace(0, 0.6, 73)
    a, m, s, c = 0.15, 0.31, 0.06, -0.1
    y = a * np.exp(-((t - m) ** 2) / (2 * s * s)) + c + rng.normal(0, 0.002, t.size)

    def g(x, a, m, s, c):
        return a * np.exp(-((x - m) ** 2) / (2 * s * s)) + c

    ref, _ = curve_fit(g, t, y, p0=[0.1, 0.3, 0.1, 0.0])
    res = fit.fit_trial(t, y, Cycles(np.array([0.0]), np.array([0.6])))
    p = res.fits[0].params
    np.testing.assert_allclose(
        [p["theta_hmax"], p["mu"], p["sigma_h"], p["head_offset"]], ref, rtol=1e-4, atol=1e-6
    )


@pytest.mark.parametrize("n_peaks", [1, 2])
def test_analytic_jacobian_matches_finite_differences(n_peaks):
    from scipy.optimize import approx_fprime

    rng = np.random.default_rng(n_peaks)
    step = 0.5
    th = np.sort(rng.uniform(0, step * n_peaks, 40))
    te = np.sort(rng.uniform(0, step * n_peaks, 30))
    x = np.array([0.2, -0.1][:n_peaks] + [0.2, 0.07, 0.05, 1.7, 0.03, 0.05, 0.02])
    names = fit.parameter_names(n_peaks)

    def residual(v):
        p = dict(zip(names, v, strict=True))
        T = step * n_peaks
        return np.concatenate(
            [
                fit.cycle_model(p, th, 0.0, T, n_peaks, "head") * 0.3,
                fit.cycle_model(p, te, 0.0, T, n_peaks, "eye") * 0.2,
            ]
        )

    numeric = np.array([approx_fprime(x, lambda v, i=i: residual(v)[i], 1e-7) for i in range(70)])
    analytic = fit._jacobian(x, th, te, 0.0, step, n_peaks, 0.3, 0.2)
    np.testing.assert_allclose(analytic, numeric, atol=5e-6)


def test_eye_left_out_when_a_blink_hides_the_peak():
    ch = Character(alpha=1.5, sigma_h_s=0.07, sigma_e_s=0.06, t_e_s=0.02)
    gen = model.generate_scene("walking", [Obstacle((5.0, 0.0, 0.0))], ch, fps=120.0)
    eye = gen.eye_pitch.copy()
    c = int(np.argmax(gen.head_peak))
    t0, t1 = gen.cycles.start[c], gen.cycles.end[c]
    mid = (t0 + t1) / 2
    eye[(gen.time_s > mid - 0.12) & (gen.time_s < mid + 0.12)] = np.nan  # a blink at the peak
    f = fit.fit_cycle(gen.time_s, gen.head_pitch, t0, t1, t_eye=gen.time_s, eye=eye)
    assert "eye left out" in f.message and np.isnan(f.params["alpha"]) and f.n_eye == 0
    assert f.params["theta_hmax"] == pytest.approx(gen.head_peak[c], rel=0.02)
    ok = fit.fit_cycle(gen.time_s, gen.head_pitch, t0, t1, t_eye=gen.time_s, eye=gen.eye_pitch)
    assert ok.params["alpha"] == pytest.approx(1.5, rel=0.03)

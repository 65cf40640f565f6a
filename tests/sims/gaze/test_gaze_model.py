"""Model identities (Eq. 1-10), scenes and several obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cgstore.formats.errors import NumericalError
from cgstore.sims.gaze import model
from cgstore.sims.gaze.model import Attention, Character, Obstacle
from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=60, deadline=None)
@given(
    alpha=st.floats(0.2, 8.0),
    h=st.floats(0.8, 2.0),
    l=st.floats(0.5, 10.0),
    theta_b=st.floats(-0.2, 0.2),
    vmax_deg=st.floats(10, 35),
    beta=st.floats(5.0, 60.0),
)
def test_closed_form_reproduces_theta_g_at_mu(alpha, h, l, theta_b, vmax_deg, beta):
    """Eq. 8-10 with t_E = 0: theta_H(mu) + theta_E(mu) + theta_B + theta_V = theta_G (Eq. 5)."""
    ch = Character(alpha=alpha, t_e_s=0.0, theta_b_rad=theta_b, beta_m_per_rad=beta)
    vmax = math.radians(vmax_deg)
    g = float(model.obstacle_angle(h, l))
    head_peak, eye_peak = model.peak_amplitudes(g, l, ch, vmax)
    t0, T = 1.0, 0.5
    mu = t0 + T / 2
    head, eye = model.cycle_curves(np.array([mu]), t0, T, [float(head_peak)], ch)
    total = head[0] + eye[0] + theta_b + float(model.view_angle(l, vmax, beta))
    assert total == pytest.approx(g, abs=1e-12)
    np.testing.assert_allclose(head[0], head_peak)  # the peak is at mu = T_F / 2
    # alpha scaling (Eq. 6): theta_Hmax = alpha theta_Emax, and Eq. 10's denominator
    assert float(head_peak) == pytest.approx(alpha * float(eye_peak), rel=1e-12, abs=1e-15)
    rest = g - theta_b - float(model.view_angle(l, vmax, beta))
    assert float(eye_peak) == pytest.approx(rest / (1 + alpha), abs=1e-12)


def test_walking_theta_g_is_arctan_h_over_l():
    np.testing.assert_allclose(model.obstacle_angle(1.6, 3.2), math.atan(0.5))
    gen = model.generate_scene("walking", [Obstacle((8.0, 0.0, 0.0))], Character(eye_height_m=1.6))
    sc = gen.scene
    mids = gen.cycles.start + sc.step_time_s / 2
    l = 8.0 - sc.speed_m_s * mids
    ahead = l > 0
    np.testing.assert_allclose(gen.distance_m[ahead], l[ahead])
    np.testing.assert_allclose(gen.theta_g[ahead], np.arctan(1.6 / l[ahead]))
    # after passing the obstacle nothing is attended: zero amplitude, curves back to 0
    assert np.all(np.isnan(gen.theta_g[~ahead])) and np.all(gen.head_peak[~ahead] == 0)
    assert abs(gen.head_pitch[-1]) < 1e-6


def test_alpha_scaling_of_generated_curves():
    obs = [Obstacle((5.0, 0.0, 0.0))]
    a = model.generate_scene("walking", obs, Character(alpha=1.0, t_e_s=0.0))
    b = model.generate_scene("walking", obs, Character(alpha=3.0, t_e_s=0.0))
    rest_a = a.head_peak * (1 + 1 / 1.0)
    rest_b = b.head_peak * (1 + 1 / 3.0)
    np.testing.assert_allclose(rest_a, rest_b, atol=1e-12)  # theta_H + theta_E is alpha-free
    seen = a.head_peak != 0
    assert seen.sum() >= 5
    np.testing.assert_allclose(b.head_peak[seen] / a.head_peak[seen], 2 / (1 + 1 / 3.0), rtol=1e-9)
    # within one cycle the eye curve is the head curve divided by alpha (same width, no lag)
    ch = Character(alpha=3.0, t_e_s=0.0, sigma_h_s=0.07, sigma_e_s=0.07)
    t = np.linspace(0, 0.5, 51)
    head, eye = model.cycle_curves(t, 0.0, 0.5, [0.3], ch)
    np.testing.assert_allclose(head, 3.0 * eye, atol=1e-15)


@pytest.mark.parametrize("t_e", [0.04, 0.01, 0.001, 0.0])
def test_t_e_to_zero_limit(t_e):
    """With a lag, the sum at mu misses theta_G by theta_Emax (1 - exp(-t_E^2 / 2 sigma_E^2))."""
    ch = Character(alpha=1.2, t_e_s=t_e, sigma_e_s=0.05)
    vmax = math.radians(20)
    g, l = float(model.obstacle_angle(1.6, 2.5)), 2.5
    head_peak, eye_peak = model.peak_amplitudes(g, l, ch, vmax)
    head, eye = model.cycle_curves(np.array([0.25]), 0.0, 0.5, [float(head_peak)], ch)
    total = head[0] + eye[0] + float(model.view_angle(l, vmax, ch.beta_m_per_rad))
    expected_gap = float(eye_peak) * (1 - math.exp(-(t_e**2) / (2 * 0.05**2)))
    assert g - total == pytest.approx(expected_gap, abs=1e-12)
    if t_e == 0.0:
        assert total == pytest.approx(g, abs=1e-12)


def test_scenes_view_angles_and_running():
    assert math.degrees(model.SCENES["walking"].theta_vmax_rad) == pytest.approx(20)
    assert math.degrees(model.SCENES["running"].theta_vmax_rad) == pytest.approx(30)
    obs = [Obstacle((10.0, 0.0, 0.0))]
    walk = model.generate_scene("walking", obs, duration_s=2.0)
    run = model.generate_scene("running", obs, duration_s=2.0)
    assert np.median(np.diff(run.cycles.start)) < np.median(np.diff(walk.cycles.start))
    # the wider view angle while running lowers the head amplitude at the same geometry
    ch = Character()
    g, l = float(model.obstacle_angle(1.6, 4.0)), 4.0
    hw, _ = model.peak_amplitudes(g, l, ch, model.SCENES["walking"].theta_vmax_rad)
    hr, _ = model.peak_amplitudes(g, l, ch, model.SCENES["running"].theta_vmax_rad)
    assert float(hr) < float(hw)


def test_stairs_watch_the_next_step():
    gen = model.generate_scene("stairs", [], Character(eye_height_m=1.6))
    sc = gen.scene
    edges = sc.stair_start_m + np.arange(sc.stair_steps) * sc.stair_tread_m
    for c in range(gen.cycles.start.size):
        if np.isnan(gen.distance_m[c]):
            continue
        x_mid = 0.0 + sc.speed_m_s * (gen.cycles.start[c] + sc.step_time_s / 2)
        nxt = edges[edges > x_mid][0]
        assert gen.distance_m[c] == pytest.approx(nxt - x_mid)
        k = int(np.flatnonzero(edges == nxt)[0])
        eye_z = float(model.ground_height(sc, np.asarray(x_mid))) + 1.6
        assert gen.theta_g[c] == pytest.approx(
            math.atan2(eye_z - (k + 1) * sc.stair_rise_m, nxt - x_mid)
        )
    assert gen.ground_m[-1] == pytest.approx(sc.stair_steps * sc.stair_rise_m)


def test_several_obstacles_nearest_and_saliency():
    obs = [Obstacle((3.0, 0.0, 0.0), saliency=1.0), Obstacle((6.0, 0.0, 0.0), saliency=20.0)]
    g, l = model.attend(0.0, 1.6, obs, Attention("nearest"))
    assert l == pytest.approx(3.0) and g == pytest.approx(math.atan2(1.6, 3.0))
    g2, l2 = model.attend(0.0, 1.6, obs, Attention("saliency", saliency_distance_m=3.0))
    w = np.array([1.0 * math.exp(-1.0), 20.0 * math.exp(-2.0)])
    w /= w.sum()
    assert l2 == pytest.approx(w @ [3.0, 6.0])
    assert g2 == pytest.approx(w @ [math.atan2(1.6, 3.0), math.atan2(1.6, 6.0)])
    # behind the character, or beyond the attention range: ignored
    assert model.attend(7.0, 1.6, obs, Attention()) is None
    assert model.attend(0.0, 1.6, obs, Attention(attention_range_m=2.0)) is None


def test_any_frame_rate_gives_the_same_curve():
    obs = [Obstacle((5.0, 0.0, 0.0))]
    a = model.generate_scene("walking", obs, fps=120.0, duration_s=3.0)
    b = model.generate_scene("walking", obs, fps=30.0, duration_s=3.0)
    np.testing.assert_allclose(a.head_pitch[::4], b.head_pitch, atol=1e-12)
    np.testing.assert_allclose(a.eye_pitch[::4], b.eye_pitch, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha": 0.0}, "Character.alpha must be a positive number"),
        ({"sigma_h_s": -1.0}, "Character.sigma_h_s must be a positive number"),
        ({"beta_m_per_rad": float("nan")}, "beta_m_per_rad must be a positive number"),
    ],
)
def test_bad_character(kwargs, message):
    with pytest.raises(NumericalError, match=message):
        Character(**kwargs)


def test_bad_scene_and_choice():
    with pytest.raises(NumericalError, match="unknown scene 'swimming'"):
        model.generate_scene("swimming")
    with pytest.raises(NumericalError, match="expected nearest or saliency"):
        Attention("loudest")


def test_curved_path_obstacles_ahead_along_the_walking_direction():
    # walk +x for 4 m, then turn to +y; an obstacle off the first leg is seen only after the turn
    path = [(0.0, 0.0), (4.0, 0.0), (4.0, 10.0)]
    obs = [Obstacle((4.0, 6.0, 0.0))]
    gen = model.generate_scene("walking", obs, Character(), fps=60.0, path=path)
    np.testing.assert_allclose(gen.xy_m[0], [0.0, 0.0])
    chords = np.hypot(*np.diff(gen.xy_m, axis=0).T)
    np.testing.assert_allclose(np.diff(gen.along_m), 1.3 / 60.0)
    assert np.all(chords <= 1.3 / 60.0 + 1e-12)  # equal, except across the corner
    assert np.sum(chords < 1.3 / 60.0 - 1e-9) == 1
    assert gen.heading_rad[0] == 0.0 and gen.heading_rad[-1] == pytest.approx(math.pi / 2)
    sc = gen.scene
    for c in range(gen.cycles.start.size):
        s_mid = sc.speed_m_s * (gen.cycles.start[c] + sc.step_time_s / 2)
        p, h = model.path_points(np.array(path), np.array([s_mid]))
        d = np.array([4.0, 6.0]) - p[0]
        ahead = d @ [math.cos(h[0]), math.sin(h[0])] > 0
        if ahead:
            assert gen.distance_m[c] == pytest.approx(np.hypot(*d))
        else:
            assert np.isnan(gen.distance_m[c])
    assert np.isfinite(gen.distance_m).any() and np.isnan(gen.distance_m).any()
    with pytest.raises(NumericalError, match="at least two"):
        model.path_points(np.array([[0.0, 0.0]]), np.array([0.0]))

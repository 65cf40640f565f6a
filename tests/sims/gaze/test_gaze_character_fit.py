"""Fitting the closed-form model's character parameters to a whole generated trial."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cgstore.sims.gaze import model
from cgstore.sims.gaze.fit_character import fit_character
from cgstore.sims.gaze.model import Character, Obstacle


@pytest.mark.parametrize("scene", ["walking", "running"])
def test_recovers_the_character_from_noisy_curves(scene):
    truth = Character(
        alpha=2.2,
        sigma_h_s=0.07,
        sigma_e_s=0.05,
        t_e_s=0.03,
        beta_m_per_rad=15.0,
        theta_b_rad=math.radians(3),
    )
    obs = [Obstacle((6.0, 0.0, 0.0)), Obstacle((14.0, 0.0, 0.0))]
    gen = model.generate_scene(scene, obs, truth, fps=100.0)
    rng = np.random.default_rng(11)
    noise = math.radians(0.2)
    head = gen.head_pitch + rng.normal(0, noise, gen.time_s.size) + 0.05
    eye = gen.eye_pitch + rng.normal(0, noise, gen.time_s.size) - 0.02
    res = fit_character(
        gen.time_s,
        head,
        gen.cycles,
        gen.theta_g,
        gen.distance_m,
        t_eye=gen.time_s,
        eye=eye,
        theta_vmax_rad=gen.scene.theta_vmax_rad,
    )
    ch = res.character
    assert ch.alpha == pytest.approx(2.2, rel=0.05)
    assert ch.sigma_h_s == pytest.approx(0.07, rel=0.05)
    assert ch.sigma_e_s == pytest.approx(0.05, rel=0.08)
    assert ch.t_e_s == pytest.approx(0.03, abs=0.005)
    # beta and theta_B both shift Eq. 8's angle; their combination is what the data fix
    l = gen.distance_m[np.isfinite(gen.distance_m)]
    shift_truth = truth.theta_b_rad - l / truth.beta_m_per_rad
    shift_fit = ch.theta_b_rad - l / ch.beta_m_per_rad
    np.testing.assert_allclose(shift_fit, shift_truth, atol=math.radians(0.3))
    assert res.head_offset == pytest.approx(0.05, abs=2e-3)
    assert res.rmse_head_deg < 0.25 and res.rmse_eye_deg < 0.25

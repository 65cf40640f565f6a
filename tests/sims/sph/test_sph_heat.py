"""Heat conduction and melting against closed forms (Gaussian pulse, contact, Stefan)."""

from __future__ import annotations

import numpy as np
import pytest
from _sph_scenes import box
from cgstore.sims.sph.phase import (
    resting_state,
    temperature_from_enthalpy,
)
from cgstore.sims.sph.scenes import build_scene
from cgstore.sims.sph.solver import Solver, SolverSettings
from cgstore.sims.sph.state import AIR, ICE, WATER, Materials
from cgstore.sims.sph.timestep import TimeStepLimits
from scipy.optimize import brentq
from scipy.special import erf, erfc


@pytest.mark.parametrize("model", ["cleary_monaghan", "paper"])
def test_gaussian_pulse_matches_analytic_solution(model):
    L, dx, s0, amp, base = 1.0, 0.02, 0.08, 5.0, 20.0
    g = (np.arange(int(L / dx)) + 0.5) * dx
    X, Z = np.meshgrid(g, g, indexing="ij")
    x = np.zeros((X.size, 3))
    x[:, 0], x[:, 2] = X.ravel(), Z.ravel()
    r2 = (x[:, 0] - 0.5) ** 2 + (x[:, 2] - 0.5) ** 2
    mat = Materials.default()
    alpha = mat.diffusivity()[WATER]
    st = resting_state(
        x, np.full(len(x), WATER), base + amp * np.exp(-r2 / (2 * s0**2)), mat, dx, 2
    )
    cfg = SolverSettings(
        dim=2,
        spacing=dx,
        h_force=2 * dx,
        h_heat=2 * dx,
        gravity=(0, 0, 0),
        dynamics=False,
        box=(L, 0, L),
        heat_model=model,
    )
    sol = Solver(st, mat, cfg)
    while sol.time < 1.5 * s0**2 / (2 * alpha):  # variance grows 2.5x
        sol.step()
    s2 = s0**2 + 2 * alpha * sol.time
    d = 2
    analytic = base + amp * (s0**2 / s2) ** (d / 2) * np.exp(-r2 / (2 * s2))
    err = np.abs(sol.state.temperature - analytic).max() / amp
    assert err < 0.01, err
    # and it did diffuse: the peak fell to 40 % of the initial one
    assert sol.state.temperature.max() - base < 0.45 * amp


def test_contact_temperature_of_two_bodies_is_effusivity_weighted():
    dx = 1e-3
    mat = Materials.default()
    # body B: a conductive non-melting solid (stored in the air slot, Eq. 7 off)
    mat.rest_density[AIR], mat.conductivity[AIR], mat.heat_capacity[AIR] = 1000.0, 2.0, 1000.0
    mat.air_theta = 0.0
    n = 150
    xs = np.r_[-(np.arange(n) + 0.5)[::-1] * dx, (np.arange(n) + 0.5) * dx]
    x = np.zeros((len(xs), 3))
    x[:, 0] = xs
    ta, tb = 80.0, 20.0
    phase = np.where(xs < 0, WATER, AIR)
    st = resting_state(x, phase, np.where(xs < 0, ta, tb), mat, dx, 1)
    cfg = SolverSettings(
        dim=1, spacing=dx, h_force=2 * dx, h_heat=2 * dx, gravity=(0, 0, 0), dynamics=False
    )
    sol = Solver(st, mat, cfg)
    while sol.time < 60.0:
        sol.step()
    k, rho, c = mat.conductivity, mat.rest_density, mat.heat_capacity
    ea = np.sqrt(k[WATER] * rho[WATER] * c[WATER])
    eb = np.sqrt(k[AIR] * rho[AIR] * c[AIR])
    tc = (ea * ta + eb * tb) / (ea + eb)
    aa, ab = mat.diffusivity()[WATER], mat.diffusivity()[AIR]
    t = sol.time
    analytic = np.where(
        xs < 0,
        tc + (ta - tc) * erf(-xs / (2 * np.sqrt(aa * t))),
        tc + (tb - tc) * erf(xs / (2 * np.sqrt(ab * t))),
    )
    err = np.abs(sol.state.temperature - analytic).max() / (ta - tb)
    assert err < 0.02, err
    # interface temperature from the two particles beside x = 0 (flux continuity)
    i = n - 1
    ka, kb = k[WATER], k[AIR]
    t_if = (ka * sol.state.temperature[i] + kb * sol.state.temperature[i + 1]) / (ka + kb)
    assert abs(t_if - tc) < 0.02 * (ta - tb), (t_if, tc)


def test_heat_energy_is_conserved_in_a_closed_box_with_flow_and_melting():
    scene = {
        "name": "mix",
        "dim": 2,
        "spacing": 0.01,
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0, 0.2]},
        "air": {"fill": True, "temperature": 30.0},
        "materials": {"sound_speed": 10.0},
        "bodies": [
            box("ice", "ice", [0.05, 0, 0.0], [0.1, 0, 0.05], -1.0),
            box("water", "water", [0.12, 0, 0.0], [0.2, 0, 0.1], 60.0),
        ],
        "solver": {"artificial_viscosity": 0.05},
    }
    b = build_scene(scene)
    sol = Solver(b.state, b.materials, b.settings)
    e0 = sol.heat_energy()
    ice = b.state.phase == ICE
    e_ice0 = float(np.sum(b.state.mass[ice] * b.state.e[ice]))
    scale = float(np.sum(b.state.mass * np.abs(b.state.e)))
    for _ in range(150):
        sol.step()
    assert abs(sol.heat_energy() - e0) < 1e-11 * scale
    # heat flowed from the warm air and water into the ice
    assert float(np.sum(sol.state.mass[ice] * sol.state.e[ice])) > e_ice0 + 1e-6 * scale
    assert np.abs(sol.state.v).max() > 0  # it moved


def _neumann_lambda(mat: Materials, t_hot: float, t_cold: float) -> float:
    """Root of the Neumann two-phase Stefan condition for melting (equal densities).

    St_l / (exp(l^2) erf(l)) - St_s / (nu exp(nu^2 l^2) erfc(nu l)) = l sqrt(pi),
    St_l = c_l (T_hot - 0) / L, St_s = c_s (0 - T_cold) / L, nu = sqrt(alpha_l / alpha_s).
    """
    kl, ks = mat.conductivity[WATER], mat.conductivity[ICE]
    cl, cs = mat.heat_capacity[WATER], mat.heat_capacity[ICE]
    rho, latent = mat.rest_density[WATER], mat.latent_heat
    nu = np.sqrt((kl / (rho * cl)) / (ks / (rho * cs)))
    stl, sts = cl * t_hot / latent, cs * (-t_cold) / latent

    def f(lam):
        return (
            stl / (np.exp(lam**2) * erf(lam))
            - sts / (nu * np.exp(nu**2 * lam**2) * erfc(nu * lam))
            - lam * np.sqrt(np.pi)
        )

    return brentq(f, 1e-4, 2.0)


def test_stefan_problem_matches_neumann_solution():
    mat = Materials.default()  # water 0.6 W/m/K, 4186 J/kg/K; ice 2.22, 2050; L 334 kJ/kg
    assert mat.rest_density[ICE] == mat.rest_density[WATER]  # equal densities
    lam = _neumann_lambda(mat, 10.0, -10.0)
    # the issue quotes lambda ~ 0.1977 for "standard properties"; ours give 0.2007
    assert lam == pytest.approx(0.1977, rel=0.02)
    dx, nfix, length = 1e-3, 4, 0.15
    xs = np.r_[-(np.arange(nfix) + 0.5) * dx, (np.arange(int(length / dx)) + 0.5) * dx]
    x = np.zeros((len(xs), 3))
    x[:, 0] = xs
    phase = np.where(xs < 0, WATER, ICE)
    st = resting_state(x, phase, np.where(xs < 0, 10.0, -10.0), mat, dx, 1, fixed=xs < 0)
    cfg = SolverSettings(
        dim=1,
        spacing=dx,
        h_force=2 * dx,
        h_heat=2 * dx,
        gravity=(0, 0, 0),
        dynamics=False,
        limits=TimeStepLimits(heat=0.1),
    )
    sol = Solver(st, mat, cfg)
    alpha_l = mat.diffusivity()[WATER]
    fronts = []
    for t_end in (900.0, 3600.0):
        while sol.time < t_end:
            sol.step()
        melted = np.clip(sol.state.e[xs > 0] / mat.latent_heat, 0, 1).sum() * dx
        fronts.append((sol.time, melted))
    (t1, s1), (t2, s2) = fronts
    analytic = 2 * lam * np.sqrt(alpha_l * t2)
    assert s2 == pytest.approx(analytic, rel=0.05)  # 5 % at 9 particles of melt
    lam_fit = (s2 - s1) / (np.sqrt(t2) - np.sqrt(t1)) / (2 * np.sqrt(alpha_l))
    assert lam_fit == pytest.approx(lam, rel=0.02)  # growth rate ~ sqrt(t) within 2 %
    # the front is a latent-heat band, not a threshold: partially melted particles exist
    frac = sol.state.e[xs > 0] / mat.latent_heat
    assert np.any((frac > 0.05) & (frac < 0.95))
    t = temperature_from_enthalpy(sol.state.e, sol.state.phase, mat)
    assert np.all(t[xs > 0] <= 10.0 + 1e-9)


def test_phase_changes_through_the_latent_band_with_hysteresis():
    from cgstore.sims.sph.phase import melt_fraction, update_phases

    mat = Materials.default()
    lat = mat.latent_heat
    e = np.array([-10.0, 0.5 * lat, lat, 0.5 * lat, 0.0, 1e-9 + lat])
    phase = np.array([ICE, ICE, ICE, WATER, WATER, WATER], np.int8)
    body = np.array([0, 0, 0, -1, -1, -1], np.int32)
    assert update_phases(e, phase, body, lat) == 2
    # half-melted ice stays ice (and in its body); fully melted ice is water and leaves it
    assert phase.tolist() == [ICE, ICE, WATER, WATER, ICE, WATER]
    assert body.tolist() == [0, 0, -1, -1, -1, -1]
    t = temperature_from_enthalpy(e, phase, mat)
    assert t[1] == 0.0 and t[3] == 0.0 and t[0] < 0  # the band sits at 0 degC
    mf = melt_fraction(e, phase, mat)
    np.testing.assert_allclose(mf, [0, 0.5, 1, 0.5, 0, 1])

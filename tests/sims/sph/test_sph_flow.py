"""WCSPH flow against closed forms and experiments; stability errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _sph_scenes import box
from cgstore.formats.errors import FormatError, NumericalError
from cgstore.sims.sph.scene_library import water_column
from cgstore.sims.sph.scenes import build_scene, dam_break, load_scene, validate_scene
from cgstore.sims.sph.solver import Solver
from cgstore.sims.sph.state import WATER

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "sph"


def test_resting_column_carries_hydrostatic_pressure():
    # settled first (a lattice start rings with the full hydrostatic amplitude, acoustic
    # period 0.04 s), then free for 0.2 s; layer pressures averaged over the last 0.1 s
    sc = water_column()
    sc["solver"]["settle_steps"] = 1250  # 0.5 s at the acoustic step 0.4 h / c
    b = build_scene(sc)
    sol = Solver(b.state, b.materials, b.settings)
    w = b.state.phase == WATER
    centres = np.arange(0.005, 0.17, 0.01)  # below the free-surface kernel deficiency
    acc, k = np.zeros(len(centres)), 0
    while sol.time < 0.2:
        sol.step()
        if sol.time > 0.1:
            z, p = sol.state.x[w, 2], sol.state.p[w]
            acc += [p[np.abs(z - zc) < 0.005].mean() for zc in centres]
            k += 1
    expected = 1000.0 * 9.81 * (0.2 - centres)
    errs = np.abs(acc / k - expected) / (1000.0 * 9.81 * 0.2)
    assert errs.mean() < 0.02 and errs.max() < 0.05, errs
    assert sol.kinetic_energy() < 1e-2  # at rest


def _csv(name):
    rows = [ln for ln in (DATA / name).read_text().splitlines() if ln and ln[0] != "#"]
    assert rows[0] == "T,Z"
    return np.array([[float(v) for v in ln.split(",")] for ln in rows[1:]])


def test_dam_break_front_within_band_of_both_experiments():
    L = 0.146
    sc = dam_break(column_width_m=L, resolution=20, tank_widths=5.0)
    b = build_scene(sc)
    sol = Solver(b.state, b.materials, b.settings)
    scale = math.sqrt(2 * 9.81 / L)
    T, Z = [0.0], [1.0]
    while sol.time * scale < 3.15:
        sol.step()
        if sol.step_count % 10 == 0:
            w = sol.state.phase == WATER
            T.append(sol.time * scale)
            Z.append(sol.state.x[w, 0].max() / L)
    T, Z = np.array(T), np.array(Z)
    ko = _csv("dambreak_koshizuka_oka_1996.csv")
    mm = _csv("dambreak_martin_moyce_1952.csv")
    checked = 0
    for t_exp in np.r_[ko[ko[:, 0] > 0.3, 0], mm[mm[:, 0] < 3.15, 0]]:
        refs = [np.interp(t_exp, ko[:, 0], ko[:, 1])]
        if mm[0, 0] <= t_exp <= mm[-1, 0]:
            refs.append(np.interp(t_exp, mm[:, 0], mm[:, 1]))
        z_sim = np.interp(t_exp, T, Z)
        # band: the two digitisations differ by up to ~9 %; SPH without wall friction
        # runs ahead of experiments (gate release, friction) - we allow 5 % behind the
        # slower and 15 % ahead of the faster
        assert 0.95 * min(refs) <= z_sim <= 1.15 * max(refs), (t_exp, z_sim, refs)
        checked += 1
    assert checked >= 10
    assert Z[-1] > 3.5  # the surge really travelled


def _blob(temp, z_lo):
    return {
        "name": "air",
        "dim": 2,
        "spacing": 0.01,
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0, 0.2]},
        "air": {"fill": True, "temperature": 20.0},
        "materials": {"sound_speed": 20.0, "buoyancy_sigma": 0.5},
        "bodies": [box("blob", "air", [0.07, 0, z_lo], [0.13, 0, z_lo + 0.06], temp)],
        "solver": {"heat": False, "artificial_viscosity": 0.2},
    }


@pytest.mark.parametrize(("temp", "z_lo", "sign"), [(60.0, 0.02, 1), (0.0, 0.12, -1)])
def test_warm_air_rises_and_cold_air_sinks(temp, z_lo, sign):
    b = build_scene(_blob(temp, z_lo))
    sol = Solver(b.state, b.materials, b.settings)
    blob = np.abs(b.state.temperature - temp) < 1e-9
    z0 = b.state.x[blob, 2].mean()
    vmax = 0.0
    while sol.time < 0.4:
        sol.step()
        vmax = max(vmax, abs(sol.state.v[blob, 2].mean()))
    dz = sol.state.x[blob, 2].mean() - z0
    assert sign * dz > 0.003, dz
    # order of magnitude: sqrt(g' D) with g' from the Eq. 7 rest densities
    mat = b.materials
    rho = [mat.rest_density[2] / (1 + t * mat.air_theta) for t in (20.0, temp)]
    g_red = 9.81 * abs(rho[0] - rho[1]) / rho[0]
    v_est = math.sqrt(g_red * 0.06)
    assert 0.1 * v_est < vmax < 10 * v_est, (vmax, v_est)


def test_nan_is_reported_at_the_step_it_appears_with_particle_phase_and_quantity():
    b = build_scene(water_column())
    sol = Solver(b.state, b.materials, b.settings)
    sol.step()
    sol.state.v[5, 2] = np.nan
    with pytest.raises(NumericalError, match=r"step 1, .*particle 5 \(phase water\).*velocity"):
        sol.step()
    sol2 = Solver(build_scene(water_column()).state, b.materials, b.settings)
    sol2.state.e[7] = np.inf
    with pytest.raises(NumericalError, match=r"step 0, .*particle 7 .*specific enthalpy"):
        sol2.step()


def test_blow_up_from_a_too_large_fixed_step_is_caught():
    b = build_scene(water_column(dt=0.02))
    sol = Solver(b.state, b.materials, b.settings)
    with pytest.raises(NumericalError, match=r"step \d+.*particle \d+ \(phase water\)"):
        for _ in range(200):
            sol.step()


def test_density_leaving_its_window_is_refused():
    b = build_scene(water_column(density_window=[0.1, 1.0001]))
    sol = Solver(b.state, b.materials, b.settings)
    with pytest.raises(NumericalError, match=r"density .* outside the window \[0.1, 1.0001\]"):
        for _ in range(100):
            sol.step()


def test_initial_overlap_of_bodies_is_refused():
    sc = water_column()
    sc["bodies"].append(
        {"name": "ice", "phase": "ice", "lo": [0.0, 0, 0.15], "hi": [0.05, 0, 0.25]}
    )
    with pytest.raises(NumericalError, match="initial overlap of bodies 'w' and 'ice'"):
        build_scene(sc)


@pytest.mark.parametrize(
    ("scene", "message"),
    [
        ({"nmae": "x"}, "unknown key nmae"),
        ({"solver": {"cfl": "fast"}}, r"solver.cfl must be a number"),
        ({"dim": 4}, "dim must be 1, 2 or 3"),
        ({"bodies": [{"phase": "lava"}]}, r"bodies\[0\].phase must be ice, water or air"),
        ({"bodies": [{"shape": "sphere"}]}, r"bodies\[0\] \(sphere\) needs 'center'"),
        ({"domain": {"lo": [0, 0]}}, r"domain.lo must be a list of 3 values"),
    ],
)
def test_bad_scenes_are_refused_with_the_key_named(scene, message):
    with pytest.raises(FormatError, match=message):
        validate_scene(scene)


def test_scene_files_json_and_toml_load_with_defaults(tmp_path):
    (tmp_path / "a.json").write_text('{"name": "a", "dim": 2, "spacing": 0.02}')
    (tmp_path / "b.toml").write_text('name = "b"\ndim = 2\n[solver]\ncfl = 0.3\n')
    a, b = load_scene(tmp_path / "a.json"), load_scene(tmp_path / "b.toml")
    assert a["spacing"] == 0.02 and a["solver"]["cfl"] == 0.4
    assert b["solver"]["cfl"] == 0.3 and b["output"]["frame_every"] == 20
    (tmp_path / "c.json").write_text("{nope")
    with pytest.raises(FormatError, match="not valid JSON"):
        load_scene(tmp_path / "c.json")
    with pytest.raises(FormatError, match="not a built-in scene"):
        load_scene(tmp_path / "missing.json")


def test_time_step_takes_the_tightest_of_its_limits():
    from cgstore.sims.sph.timestep import TimeStepLimits, time_step

    lim = TimeStepLimits()
    base = dict(
        h_force=0.02,
        h_heat=0.02,
        sound_speed_max=10.0,
        speed_max=0.0,
        accel_max=9.81,
        nu_max=1e-6,
        alpha_max=1e-7,
        limits=lim,
    )
    dt, name = time_step(**base)
    assert name == "acoustic" and dt == pytest.approx(0.4 * 0.02 / 10.0)
    dt, name = time_step(**{**base, "nu_max": 1.0})  # very viscous
    assert name == "viscous" and dt == pytest.approx(0.125 * 0.02**2 / 1.0)
    dt, name = time_step(**{**base, "alpha_max": 1.0, "dim": 2})  # very diffusive (air)
    assert name == "heat" and dt == pytest.approx(0.1 * 0.02**2 / (2 * 1.0))
    dt, name = time_step(**{**base, "accel_max": 1e6})
    assert name == "force" and dt == pytest.approx(0.25 * math.sqrt(0.02 / 1e6))
    dt, name = time_step(**{**base, "dynamics": False})
    assert name == "heat"
    b = build_scene(water_column(dt=1e-4))
    sol = Solver(b.state, b.materials, b.settings)
    assert sol.step() == 1e-4 and sol.last_limit == "fixed"


def test_density_contrast_removes_the_spurious_pressure_of_air_beside_ice():
    def air_density_range(model):
        sc = {
            "name": "c",
            "dim": 2,
            "spacing": 0.01,
            "domain": {"lo": [0, 0, 0], "hi": [0.1, 0, 0.1]},
            "air": {"fill": True, "temperature": 0.0},
            "bodies": [
                {"name": "ice", "phase": "ice", "lo": [0.03, 0, 0.0], "hi": [0.07, 0, 0.04]}
            ],
            "solver": {"density_model": model},
        }
        b = build_scene(sc)
        sol = Solver(b.state, b.materials, b.settings)
        air = b.state.phase == 2
        return sol.state.rho[air] / b.materials.rest_density[2]

    plain, contrast = air_density_range("mass"), air_density_range("contrast")
    assert plain.max() > 2.0  # heavy ice neighbours inflate the air density (the paper's issue)
    assert contrast.max() < 1.1 and contrast.min() > 0.5

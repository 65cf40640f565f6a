"""Sleeping particles on the ice cube in warm air (2-D slice): engagement, waking, same melt."""

from __future__ import annotations

import numpy as np
from cgstore.sims.sph.scenes import build_scene, ice_cube_warm_air
from cgstore.sims.sph.solver import Solver
from cgstore.sims.sph.state import AIR, ICE

STEPS = 800


def _scene(sleeping: bool, conductivity_factor: float = 10.0) -> dict:
    sc = ice_cube_warm_air(spacing=0.01)
    sc["dim"] = 2
    sc["domain"]["hi"] = [0.4, 0.0, 0.24]
    # the cube at 0 degC against the left wall half, so the far (right) air stays at ambient
    sc["bodies"][0].update(lo=[0.04, 0.0, 0.0], hi=[0.1, 0.0, 0.06], temperature=0.0)
    k = conductivity_factor
    sc["materials"].update(
        {
            "ice": {"conductivity": 2.22 * k},
            "water": {"conductivity": 0.6 * k},
            "air": {"conductivity": 0.026 * k},
        }
    )
    sc["solver"].update({"sleeping": sleeping, "settle_steps": 500})
    return sc


def _run(sleeping: bool, steps: int = STEPS):
    b = build_scene(_scene(sleeping))
    sol = Solver(b.state, b.materials, b.settings)
    ice0 = b.state.phase == ICE
    air = b.state.phase == AIR
    frac = []
    for _ in range(steps):
        sol.step()
        frac.append(sol.asleep[air].mean())
    s = sol.state
    heat_in = float(np.sum(s.mass[ice0] * s.e[ice0]))  # J, ice at 0 degC is e = 0
    melt = float(np.clip(s.e[ice0] / sol.mat.latent_heat, 0.0, 1.0).mean())
    return sol, heat_in, melt, float(np.mean(frac))


def test_far_air_sleeps_and_the_melting_is_unchanged():
    _, heat_off, melt_off, frac_off = _run(False)
    sol, heat_on, melt_on, frac_on = _run(True)
    assert frac_off == 0.0
    # (a) a meaningful fraction of the air sleeps on average over the run
    assert frac_on > 0.1, frac_on
    # (c) stated tolerance: heat taken up by the ice and its melt fraction within 1 %
    # (measured: 0.03 %, with ~30 % of the air asleep)
    assert heat_off > 0.0 and melt_off > 0.0
    assert abs(heat_on - heat_off) < 0.01 * heat_off, (heat_on, heat_off)
    assert abs(melt_on - melt_off) < 0.01 * melt_off, (melt_on, melt_off)
    # the ice (near the cube) never sleeps: its neighbourhood is not in thermal equilibrium
    assert not sol.asleep[sol.state.phase == ICE].any()


def test_a_sleeping_particle_wakes_when_a_disturbance_reaches_it():
    b = build_scene(_scene(True))
    sol = Solver(b.state, b.materials, b.settings)
    s = sol.state
    for _ in range(50):
        sol.step()
    asleep = np.flatnonzero(sol.asleep & (s.phase == AIR))
    assert asleep.size > 20
    # a sleeping particle 4 cm right of a kicked blob of air
    blob_c = np.array([0.3, 0.0, 0.12])
    d = np.linalg.norm(s.x[asleep] - blob_c, axis=1)
    target = asleep[np.argmin(np.abs(d - 0.04))]
    blob = np.linalg.norm(s.x - blob_c, axis=1) < 0.015
    s.v[blob & (s.phase == AIR)] = (0.0, 0.0, 0.5)  # m/s upward: a disturbance
    woke = None
    for k in range(100):
        sol.step()
        if not sol.asleep[target]:
            woke = k
            break
    assert woke is not None, "the disturbance never woke the particle"
    assert woke >= 1  # not instantaneously: the wake travels through the neighbourhoods


def test_resumed_sleeping_run_equals_the_uninterrupted_one(tmp_path):
    from cgstore.formats import store
    from cgstore.sims.sph.run import resume_run, run_scene

    sc = _scene(True)
    sc["solver"]["settle_steps"] = 200
    sc["output"] = {"steps": 60, "frame_every": 20, "t_end": None}
    run_scene(sc, tmp_path / "ref.h5")
    run_scene(sc, tmp_path / "part.h5", max_frames=2)  # frames 0 and 1 (step 20)
    resume_run(tmp_path / "part.h5")
    with (
        store.open_dataset(tmp_path / "ref.h5") as a,
        store.open_dataset(tmp_path / "part.h5") as b,
    ):
        for v in ("time", "position", "velocity", "temperature"):
            assert np.array_equal(a[v].values, b[v].values), v
        # sleepers do not move: some air kept its position exactly between frames 1 and 2
        x, air = a["position"].values, a["phase"].values[1] == AIR
        assert (np.abs(x[2] - x[1]).max(axis=1)[air] == 0.0).sum() > 20

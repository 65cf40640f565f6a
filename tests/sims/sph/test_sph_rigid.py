"""Rigid ice bodies: collisions with the walls and with each other, and floating (Archimedes)."""

from __future__ import annotations

import numpy as np
from _sph_scenes import box
from cgstore.sims.sph.scenes import build_scene
from cgstore.sims.sph.solver import Solver
from cgstore.sims.sph.state import WATER

DX = 0.01


def _ice(name, lo, hi, **extra):
    return {
        "name": name,
        "phase": "ice",
        "lo": lo,
        "hi": hi,
        "temperature": -5.0,
        "rigid": True,
        **extra,
    }


def _solver(sc):
    b = build_scene(sc)
    return Solver(b.state, b.materials, b.settings)


_SOLVER = {"heat": False, "pressure_clamp": "all", "artificial_viscosity": 0.1}


def test_dropped_cube_comes_to_rest_on_the_floor_without_tunnelling():
    sc = {
        "name": "drop",
        "dim": 2,
        "spacing": DX,
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0, 0.2]},
        "bodies": [_ice("c", [0.06, 0, 0.08], [0.12, 0, 0.14])],
        "solver": _SOLVER,
    }
    sol = _solver(sc)
    ice = sol.state.body >= 0
    lowest = []
    while sol.time < 0.6:  # free fall of 7.5 cm takes 0.12 s; impact at ~1.2 m/s
        sol.step()
        lowest.append(sol.state.x[ice, 2].min())
    # the floor is z = 0 (wall particles below it); resting particles keep dx/2 from it
    assert min(lowest) > 0.25 * DX  # never tunnels into the wall
    assert abs(lowest[-1] - 0.5 * DX) < 0.1 * DX  # at rest one half spacing above the floor
    assert np.abs(sol.body_state[0]).max() < 1e-3  # m/s and rad/s: at rest, not bouncing


def test_two_cubes_pushed_together_do_not_interpenetrate():
    sc = {
        "name": "pair",
        "dim": 2,
        "spacing": DX,
        "gravity": [0.0, 0.0, 0.0],
        "domain": {"lo": [0, 0, 0], "hi": [0.3, 0, 0.2]},
        "bodies": [
            _ice("a", [0.04, 0, 0.06], [0.1, 0, 0.12]),
            _ice("b", [0.18, 0, 0.07], [0.24, 0, 0.13]),  # offset: the hit also spins them
        ],
        "solver": _SOLVER,
    }
    sol = _solver(sc)
    sol.body_state[0, 0], sol.body_state[1, 0] = 1.0, -1.0  # m/s towards each other
    sol.state.v[sol.state.body == 0] = (1.0, 0, 0)
    sol.state.v[sol.state.body == 1] = (-1.0, 0, 0)
    a, b = sol.state.body == 0, sol.state.body == 1
    p0 = (sol.state.mass[:, None] * sol.state.v)[a | b].sum(axis=0)
    closest = np.inf
    while sol.time < 0.1:
        sol.step()
        xa, xb = sol.state.x[a], sol.state.x[b]
        closest = min(closest, float(np.linalg.norm(xa[:, None] - xb[None], axis=-1).min()))
    assert closest > 0.5 * DX  # the surfaces never cross (lattice neighbours sit 1 DX apart)
    va, vb = sol.body_state[0, 0], sol.body_state[1, 0]
    assert va < 0.0 < vb  # they bounced apart
    assert vb - va < 0.5 * 2.0  # inelastic: restitution below 0.5 with the contact damping
    p1 = (sol.state.mass[:, None] * sol.state.v)[a | b].sum(axis=0)
    assert np.abs(p1 - p0).max() < 1e-9 * sol.state.mass[a].sum()  # momentum conserved


def test_ice_floats_at_the_archimedes_depth():
    """917 / 1000 of the block under water; stated tolerance 0.75 spacing of depth."""
    h_block = 0.06
    sc = {
        "name": "float",
        "dim": 2,
        "spacing": DX,
        "domain": {"lo": [0, 0, 0], "hi": [0.24, 0, 0.24], "open_top": True},
        "materials": {"sound_speed": 20.0, "ice": {"rest_density": 917.0}},
        "bodies": [
            box("w", "water", [0, 0, 0], [0.3, 0, 0.15], 20.0),
            _ice("ice", [0.07, 0, 0.16], [0.17, 0, 0.16 + h_block]),
        ],
        "solver": {**_SOLVER, "density_model": "contrast"},
    }
    sol = _solver(sc)
    ice, water = sol.state.body >= 0, sol.state.phase == WATER
    x0 = sol.state.x[ice].copy()
    depth = []
    while sol.time < 1.0:
        sol.step()
        if sol.time > 0.5 and sol.step_count % 20 == 0:
            xi, xw = sol.state.x[ice], sol.state.x[water]
            away = (xw[:, 0] < 0.05) | (xw[:, 0] > 0.19)  # columns clear of the block
            surface = np.sort(xw[away, 2])[-10:].mean() + DX / 2
            depth.append(surface - (xi[:, 2].min() - DX / 2))
    archimedes = 917.0 / 1000.0 * h_block
    mean_depth = float(np.mean(depth))  # time average over the last 0.5 s (it bobs)
    assert abs(mean_depth - archimedes) < 0.75 * DX, (mean_depth / h_block, archimedes / h_block)
    assert depth[-1] < h_block  # part of it above the water
    xi = sol.state.x[ice]
    d0 = np.linalg.norm(x0[:, None] - x0[None], axis=-1)
    assert np.abs(np.linalg.norm(xi[:, None] - xi[None], axis=-1) - d0).max() < 1e-9  # rigid

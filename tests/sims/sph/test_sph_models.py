"""Ice-melting models: Fig. 11 submersion, hair dryer, sleeping, meshes (rigid: test_sph_rigid)."""

from __future__ import annotations

import numpy as np
import pytest
from _sph_scenes import box
from cgstore.sims.sph.scenes import build_scene
from cgstore.sims.sph.solver import Solver
from cgstore.sims.sph.state import AIR, ICE

FAST = 1e5  # conductivities x 1e5: seconds of melting in a few hundred steps


def _fast_materials(**extra):
    return {
        "sound_speed": 20.0,
        "ice": {"conductivity": 2.22 * FAST},
        "water": {"conductivity": 0.6 * FAST},
        "air": {"conductivity": 0.026 * FAST},
        **extra,
    }


def test_submerged_part_of_ice_melts_faster_than_the_part_in_air():
    """The paper's Fig. 11 experiment: water and air at the same temperature."""
    sc = {
        "name": "sub",
        "dim": 2,
        "spacing": 0.01,
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0, 0.2]},
        "air": {"fill": True, "temperature": 20.0},
        "materials": _fast_materials(),
        "bodies": [
            box("ice", "ice", [0.08, 0, 0.04], [0.12, 0, 0.16], -1.0),
            box("w1", "water", [0, 0, 0], [0.2, 0, 0.0399], 20.0),
            box("w2", "water", [0, 0, 0.04], [0.0799, 0, 0.1], 20.0),
            box("w3", "water", [0.1201, 0, 0.04], [0.2, 0, 0.1], 20.0),
        ],
        "solver": {"artificial_viscosity": 0.1},
    }
    b = build_scene(sc)
    sol = Solver(b.state, b.materials, b.settings)
    ice = b.state.phase == ICE
    z = b.state.x[:, 2]
    low, up = ice & (z < 0.1), ice & (z > 0.1)
    for _ in range(300):
        sol.step()
    melt = np.clip(sol.state.e / b.materials.latent_heat, 0, 1)
    assert melt[low].mean() > 0.2
    assert melt[low].mean() > 5 * melt[up].mean()


def _dryer_scene(with_source):
    src = [
        {
            "position": [0.0, 0, 0.1],
            "direction": [1, 0, 0],
            "half_angle_deg": 25,
            "range": 0.05,
            "temperature": 80.0,
            "speed": 1.0,
        }
    ]
    return {
        "name": "dryer",
        "dim": 2,
        "spacing": 0.01,
        "domain": {"lo": [0, 0, 0], "hi": [0.3, 0, 0.2]},
        "air": {"fill": True, "temperature": 0.0},
        "materials": _fast_materials(),
        "bodies": [
            box("i1", "ice", [0.1, 0, 0.06], [0.13, 0, 0.14], -1.0),
            box("i2", "ice", [0.18, 0, 0.06], [0.21, 0, 0.14], -1.0),
        ],
        "sources": src if with_source else [],
        "ambient": {"temperature": 0.0, "width": 0.02, "rate": 20.0},
        "solver": {"artificial_viscosity": 0.1},
    }


def test_hair_dryer_heats_the_icicle_it_points_at_first():
    out = {}
    for with_source in (True, False):
        b = build_scene(_dryer_scene(with_source))
        sol = Solver(b.state, b.materials, b.settings)
        x, ph = b.state.x, b.state.phase
        first, second = (ph == ICE) & (x[:, 0] < 0.15), (ph == ICE) & (x[:, 0] > 0.15)
        for _ in range(300):
            sol.step()
        air = sol.state.phase == AIR
        out[with_source] = (
            sol.state.e[first].mean(),
            sol.state.e[second].mean(),
            sol.state.temperature[air].max(),
        )
    (e1, e2, tmax), (f1, f2, _) = out[True], out[False]
    assert tmax > 20.0  # the emitter heated the air in its cone
    assert e1 > e2 + 300.0  # J/kg: the first icicle got the warm stream
    assert e1 > f1 + 300.0  # and more than without the dryer
    assert abs(e2 - f2) < 0.2 * abs(e1 - f1)  # the second one barely noticed (yet)


def test_sleeping_far_particles_leaves_the_melting_unchanged():
    def run(sleeping):
        sc = {
            "name": "sleep",
            "dim": 2,
            "spacing": 0.01,
            "domain": {"lo": [0, 0, 0], "hi": [0.4, 0, 0.2]},
            "air": {"fill": True, "temperature": 20.0},
            "materials": _fast_materials(),
            "bodies": [box("ice", "ice", [0.05, 0, 0.0], [0.09, 0, 0.04], -1.0)],
            "solver": {"dynamics": False, "sleeping": sleeping, "sleep_temp_eps": 1e-3},
        }
        b = build_scene(sc)
        sol = Solver(b.state, b.materials, b.settings)
        asleep = []
        for _ in range(400):
            sol.step()
            asleep.append(sol.asleep.mean())
        return sol.state.e[sol.state.phase != 3].copy(), float(np.mean(asleep))

    e_awake, _ = run(False)
    e_sleep, asleep = run(True)
    assert asleep > 0.3  # far air at ambient temperature slept
    # stated tolerance: enthalpies agree to 1e-4 of the latent heat
    assert np.abs(e_sleep - e_awake).max() < 1e-4 * 334000.0


def test_closed_mesh_is_voxelised_like_the_analytic_shape(tmp_path):
    import meshio

    # a closed cube 0.04 m, triangulated, and an icosphere-like sphere of radius 0.03
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.04
    v += 0.02
    faces = [
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
        [2, 3, 7],
        [2, 7, 6],
        [0, 2, 6],
        [0, 6, 4],
        [1, 5, 7],
        [1, 7, 3],
    ]
    meshio.write(tmp_path / "cube.obj", meshio.Mesh(v, [("triangle", np.array(faces))]))
    import pyvista as pv

    sphere = pv.Sphere(
        radius=0.03, center=(0.04, 0.04, 0.04), theta_resolution=24, phi_resolution=40
    ).triangulate()
    meshio.write(
        tmp_path / "sphere.obj",
        meshio.Mesh(
            np.asarray(sphere.points),
            [("triangle", np.asarray(sphere.faces).reshape(-1, 4)[:, 1:])],
        ),
    )

    def count(body):
        sc = {
            "name": "m",
            "dim": 3,
            "spacing": 0.005,
            "domain": {"lo": [0, 0, 0], "hi": [0.08, 0.08, 0.08], "walls": False},
            "bodies": [body],
        }
        return int((build_scene(sc).state.phase == ICE).sum())

    mesh_cube = count({"name": "c", "shape": "mesh", "file": str(tmp_path / "cube.obj")})
    box = count({"name": "c", "shape": "box", "lo": [0.02] * 3, "hi": [0.06] * 3})
    assert mesh_cube == box == 8**3
    mesh_sphere = count({"name": "s", "shape": "mesh", "file": str(tmp_path / "sphere.obj")})
    ball = count({"name": "s", "shape": "sphere", "center": [0.04] * 3, "radius": 0.03})
    assert abs(mesh_sphere - ball) <= 0.03 * ball
    assert abs(ball * 0.005**3 - 4 / 3 * np.pi * 0.03**3) < 0.05 * 4 / 3 * np.pi * 0.03**3


@pytest.mark.parametrize("bad", ["nothing.stl"])
def test_unreadable_mesh_is_a_format_error(tmp_path, bad):
    from cgstore.formats.errors import FormatError

    (tmp_path / bad).write_text("solid nothing\nendsolid\n")
    sc = {
        "name": "m",
        "dim": 3,
        "spacing": 0.01,
        "bodies": [{"name": "x", "shape": "mesh", "file": str(tmp_path / bad)}],
    }
    with pytest.raises(FormatError, match="nothing.stl"):
        build_scene(sc)


def test_with_convection_the_lower_part_of_the_ice_keeps_more_volume():
    """The paper's Fig. 10 observation, at a coarse 2-D size (ambient walls at 40 degC)."""

    def lower_melt(convection):
        sc = {
            "name": "conv",
            "dim": 2,
            "spacing": 0.01,
            "domain": {"lo": [0, 0, 0], "hi": [0.2, 0, 0.24]},
            "air": {"fill": True, "temperature": 40.0},
            "materials": {
                "sound_speed": 20.0,
                "air_theta": 0.005 if convection else 0.0,
                "buoyancy_sigma": 0.5 if convection else 0.0,
                "ice": {"conductivity": 2.22e4},
                "water": {"conductivity": 0.6e4},
                "air": {"conductivity": 0.026e5},
            },
            "bodies": [box("ice", "ice", [0.08, 0, 0.04], [0.12, 0, 0.2], -1.0)],
            "ambient": {"temperature": 40.0, "width": 0.03, "rate": 50.0},
            "solver": {"artificial_viscosity": 0.1},
        }
        b = build_scene(sc)
        sol = Solver(b.state, b.materials, b.settings)
        lower = (b.state.phase == ICE) & (b.state.x[:, 2] < 0.12)
        while sol.time < 0.5:
            sol.step()
        return float(np.clip(sol.state.e[lower] / b.materials.latent_heat, 0, 1).mean())

    off, on = lower_melt(False), lower_melt(True)
    assert off > 0.05  # it melts
    assert on < 0.95 * off, (on, off)


def test_parallel_step_equals_the_serial_one_bit_for_bit():
    from cgstore.sims.sph.scenes import dam_break

    def run(threads, parallel_min):
        b = build_scene(dam_break(resolution=8))
        b.settings.threads = threads
        b.settings.parallel_min_particles = parallel_min
        sol = Solver(b.state, b.materials, b.settings)
        for _ in range(30):
            sol.step()
        return sol.state.x.copy(), sol.state.v.copy()

    xs, vs = run(1, 10**9)
    xp, vp = run(2, 0)
    assert np.array_equal(xs, xp) and np.array_equal(vs, vp)


def test_heat_skipped_in_thermal_equilibrium_while_the_air_moves():
    def run(sleeping):
        sc = {
            "name": "sleep_dyn",
            "dim": 2,
            "spacing": 0.01,
            "domain": {"lo": [0, 0, 0], "hi": [0.3, 0, 0.2]},
            "air": {"fill": True, "temperature": 20.0},
            "materials": _fast_materials(air_theta=0.0),
            "bodies": [box("ice", "ice", [0.05, 0, 0.0], [0.09, 0, 0.04], -1.0)],
            "solver": {"artificial_viscosity": 0.1, "sleeping": sleeping, "sleep_speed_eps": 0.0},
        }
        b = build_scene(sc)
        sol = Solver(b.state, b.materials, b.settings)
        skipped = []
        for _ in range(200):
            sol.step()
            skipped.append(sol.thermal_equilibrium.mean())
        assert np.abs(sol.state.v).max() > 1e-3  # the air is moving
        return sol.state.e.copy(), float(np.mean(skipped))

    e_ref, _ = run(False)
    e_skip, skipped = run(True)
    assert skipped > 0.2  # far air skipped its heat pass on average
    assert np.abs(e_skip - e_ref).max() < 1e-6 * 334000.0

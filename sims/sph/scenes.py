"""Scenes as data: JSON or TOML documents, validated against defaults, built into particles.

A scene is a nested mapping (every key optional, defaults in :data:`DEFAULTS`)::

    name, dim (1|2|3), spacing (m), h_force_factor, h_heat_factor (support radii in spacings),
    gravity [m s-2], domain {lo, hi, walls, wall_layers, open_top, periodic},
    materials {physical, sound_speed, latent_heat, air_theta, buoyancy_sigma, t_max,
               ice|water|air|solid: {rest_density, sound_speed, viscosity, conductivity,
               heat_capacity}},
    air {fill, temperature},
    bodies [{name, phase, shape: box|sphere|cylinder|mesh, lo, hi | center, radius[, height]
             | file, scale, offset; temperature, rigid, fixed_temperature}],
    sources [{type: hair_dryer, position, direction, half_angle_deg, range, temperature,
              speed, rate}],
    ambient {temperature, width, rate} or null,
    solver {dt, cfl, force_limit, viscous_limit, heat_limit, dt_min, dt_max, pressure_clamp,
            density_model, artificial_viscosity, contact_damping, wall_viscosity, heat_model,
            dynamics, heat, rigid,
            density_window, sleeping, sleep_speed_eps, sleep_temp_eps, sleep_accel_eps,
            settle_steps, settle_damping},
    output {steps, t_end, frame_every}

Particles sit on one global lattice ``lo + (i + 1/2) spacing``; each body
claims the lattice sites inside it, two bodies claiming the same site are an
initial overlap (refused), and air fills the rest of the tank. Angles are
given in degrees in the file and used in radians inside.
"""

from __future__ import annotations

import copy
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from cgstore.formats.errors import FormatError, NumericalError
from cgstore.formats.schemas.particles import PHASES

from .boundary import box_walls
from .phase import enthalpy_from_temperature
from .scene_checks import check_fields, check_memory
from .solver import SolverSettings
from .sources import Ambient, HairDryer
from .state import AIR, SOLID, Materials, ParticleState
from .timestep import TimeStepLimits

_PHASE_DEFAULTS = {
    "rest_density": None,
    "sound_speed": None,
    "viscosity": None,
    "conductivity": None,
    "heat_capacity": None,
}

DEFAULTS: dict[str, Any] = {
    "name": "scene",
    "dim": 3,
    "spacing": 0.01,
    "h_force_factor": 2.0,
    "h_heat_factor": 2.0,
    "gravity": [0.0, 0.0, -9.81],
    "domain": {
        "lo": [0.0, 0.0, 0.0],
        "hi": [0.2, 0.2, 0.2],
        "walls": True,
        "wall_layers": 2,
        "open_top": False,
        "periodic": [False, False, False],
    },
    "materials": {
        "physical": False,
        "sound_speed": 20.0,
        "latent_heat": None,
        "air_theta": 0.005,
        "buoyancy_sigma": 0.0,
        "t_max": 100.0,
        "ice": dict(_PHASE_DEFAULTS),
        "water": dict(_PHASE_DEFAULTS),
        "air": dict(_PHASE_DEFAULTS),
        "solid": dict(_PHASE_DEFAULTS),
    },
    "air": {"fill": False, "temperature": 20.0},
    "bodies": [],
    "sources": [],
    "ambient": None,
    "solver": {
        "dt": None,
        "cfl": 0.4,
        "force_limit": 0.25,
        "viscous_limit": 0.125,
        "heat_limit": 0.1,
        "dt_min": 1e-9,
        "dt_max": None,
        "pressure_clamp": "interface",
        "density_model": "mass",
        "artificial_viscosity": 0.0,
        "contact_damping": 1.0,
        "wall_viscosity": 0.0,
        "heat_model": "cleary_monaghan",
        "dynamics": True,
        "heat": True,
        "rigid": True,
        "density_window": [0.1, 3.0],
        "sleeping": False,
        "sleep_speed_eps": 0.1,
        "sleep_temp_eps": 1e-3,
        "sleep_accel_eps": 0.3,
        "settle_steps": 0,
        "settle_damping": 0.05,
    },
    "output": {"steps": 200, "t_end": None, "frame_every": 20},
}

BODY_DEFAULTS: dict[str, Any] = {
    "name": "body",
    "phase": "ice",
    "shape": "box",
    "lo": None,
    "hi": None,
    "center": None,
    "radius": None,
    "height": None,
    "axis": 2,
    "file": None,
    "scale": 1.0,
    "offset": [0.0, 0.0, 0.0],
    "temperature": -10.0,
    "rigid": False,
    "fixed_temperature": False,
    "velocity": [0.0, 0.0, 0.0],
}

SOURCE_DEFAULTS: dict[str, Any] = {
    "type": "hair_dryer",
    "position": [0.0, 0.0, 0.0],
    "direction": [1.0, 0.0, 0.0],
    "half_angle_deg": 20.0,
    "range": 0.1,
    "temperature": 60.0,
    "speed": 1.0,
    "rate": 50.0,
}

AMBIENT_DEFAULTS: dict[str, Any] = {"temperature": 20.0, "width": 0.02, "rate": 10.0}


def _check_value(path: str, value: Any, default: Any) -> Any:
    if default is None:
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise FormatError(f"scene: {path} must be true or false, found {value!r}")
        return value
    if isinstance(default, int | float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise FormatError(f"scene: {path} must be a number, found {value!r}")
        return type(default)(value) if isinstance(default, float) else value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise FormatError(f"scene: {path} must be a string, found {value!r}")
        return value
    if isinstance(default, list) and default and not isinstance(default[0], dict):
        if not isinstance(value, list | tuple) or len(value) != len(default):
            raise FormatError(
                f"scene: {path} must be a list of {len(default)} values, found {value!r}"
            )
        pairs = enumerate(zip(value, default, strict=True))
        return [_check_value(f"{path}[{i}]", v, d) for i, (v, d) in pairs]
    return value


def _merge(path: str, given: Any, defaults: dict[str, Any]) -> dict[str, Any]:
    if not isinstance(given, dict):
        raise FormatError(f"scene: {path or 'the scene'} must be a table/object, found {given!r}")
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise FormatError(
            f"scene: unknown key {path + '.' if path else ''}{unknown[0]}; "
            f"allowed: {', '.join(sorted(defaults))}"
        )
    out = copy.deepcopy(defaults)
    for key, value in given.items():
        p = f"{path}.{key}" if path else key
        d = defaults[key]
        if isinstance(d, dict) and value is not None:
            out[key] = _merge(p, value, d)
        elif key == "bodies":
            out[key] = [_merge(f"{p}[{i}]", b, BODY_DEFAULTS) for i, b in enumerate(value)]
        elif key == "sources":
            out[key] = [_merge(f"{p}[{i}]", s, SOURCE_DEFAULTS) for i, s in enumerate(value)]
        elif key == "ambient":
            out[key] = None if value is None else _merge(p, value, AMBIENT_DEFAULTS)
        else:
            out[key] = _check_value(p, value, d)
    return out


def validate_scene(scene: dict[str, Any]) -> dict[str, Any]:
    """The scene with every default filled in, or a :class:`FormatError` naming the bad key.

    Examples
    --------
    >>> validate_scene({"name": "x", "dim": 2})["solver"]["cfl"]
    0.4
    """
    out = _merge("", scene, DEFAULTS)
    if out["dim"] not in (1, 2, 3):
        raise FormatError(f"scene: dim must be 1, 2 or 3, found {out['dim']!r}")
    if not out["spacing"] > 0:  # also refuses NaN
        raise FormatError(f"scene: spacing must be > 0 m, found {out['spacing']}")
    lo, hi = np.array(out["domain"]["lo"]), np.array(out["domain"]["hi"])
    axes = {1: [0], 2: [0, 2], 3: [0, 1, 2]}[out["dim"]]
    if np.any(hi[axes] <= lo[axes]):
        raise FormatError(f"scene: domain.hi {hi.tolist()} must exceed domain.lo {lo.tolist()}")
    for i, b in enumerate(out["bodies"]):
        if b["phase"] not in ("ice", "water", "air"):
            raise FormatError(
                f"scene: bodies[{i}].phase must be ice, water or air, found {b['phase']!r}"
            )
        if b["shape"] not in ("box", "sphere", "cylinder", "mesh"):
            raise FormatError(
                f"scene: bodies[{i}].shape must be box, sphere, cylinder or mesh, "
                f"found {b['shape']!r}"
            )
        need = {
            "box": ("lo", "hi"),
            "sphere": ("center", "radius"),
            "cylinder": ("center", "radius", "height"),
            "mesh": ("file",),
        }[b["shape"]]
        for key in need:
            if b[key] is None:
                raise FormatError(f"scene: bodies[{i}] ({b['shape']}) needs {key!r}")
    for i, s in enumerate(out["sources"]):
        if s["type"] != "hair_dryer":
            raise FormatError(f"scene: sources[{i}].type must be hair_dryer, found {s['type']!r}")
    check_fields(out)
    return out


def load_scene(path_or_name: str | os.PathLike) -> dict[str, Any]:
    """A validated scene from a built-in name or a ``.json``/``.toml`` file."""
    name = str(path_or_name)
    if name in BUILTIN:
        return validate_scene(BUILTIN[name]())
    path = Path(name)
    if not path.exists():
        raise FormatError(
            f"{path}: no such scene file, and not a built-in scene ({', '.join(BUILTIN)})"
        )
    text = path.read_text()
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except ValueError as exc:
        raise FormatError(f"{path}: not valid {path.suffix.lstrip('.').upper()} ({exc})") from None
    scene = validate_scene(data)
    for b in scene["bodies"]:
        if b["file"] is not None and not Path(b["file"]).is_absolute():
            b["file"] = str((path.parent / b["file"]).resolve())
    return scene


# --------------------------------------------------------------------------- building


@dataclass
class BuiltScene:
    """Everything a run needs: particles, materials, settings and the normalised scene."""

    state: ParticleState
    materials: Materials
    settings: SolverSettings
    scene: dict[str, Any]
    body_names: list[str]


def materials_of(scene: dict[str, Any]) -> Materials:
    """The material table of a validated scene."""
    m = scene["materials"]
    mat = Materials.default(physical=m["physical"], sound_speed=m["sound_speed"])
    if m["latent_heat"] is not None:
        mat.latent_heat = float(m["latent_heat"])
    mat.air_theta = float(m["air_theta"])
    mat.buoyancy_sigma = float(m["buoyancy_sigma"])
    mat.t_max = float(m["t_max"])
    for name, code in PHASES.items():
        for key, value in m[name].items():
            if value is not None:
                getattr(mat, key)[code] = float(value)
    return mat


def settings_of(scene: dict[str, Any]) -> SolverSettings:
    """The solver settings of a validated scene."""
    s = scene["solver"]
    dx = scene["spacing"]
    d = scene["domain"]
    lo, hi = np.array(d["lo"], float), np.array(d["hi"], float)
    box = [float(hi[k] - lo[k]) if d["periodic"][k] else 0.0 for k in range(3)]
    amb = scene["ambient"]
    return SolverSettings(
        dim=scene["dim"],
        spacing=dx,
        h_force=scene["h_force_factor"] * dx,
        h_heat=scene["h_heat_factor"] * dx,
        gravity=tuple(scene["gravity"]),
        dt_fixed=s["dt"],
        limits=TimeStepLimits(
            cfl=s["cfl"],
            force=s["force_limit"],
            viscous=s["viscous_limit"],
            heat=s["heat_limit"],
            dt_min=s["dt_min"],
            dt_max=float("inf") if s["dt_max"] is None else float(s["dt_max"]),
        ),
        pressure_clamp=s["pressure_clamp"],
        density_model=s["density_model"],
        artificial_viscosity=s["artificial_viscosity"],
        contact_damping=s["contact_damping"],
        wall_viscosity=s["wall_viscosity"],
        heat_model=s["heat_model"],
        dynamics=s["dynamics"],
        heat=s["heat"],
        rigid=s["rigid"],
        density_window=tuple(s["density_window"]),
        box=tuple(box),
        box_origin=tuple(lo),
        domain_lo=tuple(lo),
        domain_hi=tuple(hi),
        sleeping=s["sleeping"],
        sleep_speed_eps=s["sleep_speed_eps"],
        sleep_temp_eps=s["sleep_temp_eps"],
        sleep_accel_eps=s["sleep_accel_eps"],
        settle_steps=s["settle_steps"],
        settle_damping=s["settle_damping"],
        dryers=[
            HairDryer(
                position=tuple(src["position"]),
                direction=tuple(src["direction"]),
                half_angle_rad=math.radians(src["half_angle_deg"]),
                range_m=src["range"],
                temperature=src["temperature"],
                speed=src["speed"],
                rate=src["rate"],
            )
            for src in scene["sources"]
        ],
        ambient=None
        if amb is None
        else Ambient(temperature=amb["temperature"], width_m=amb["width"], rate=amb["rate"]),
    )


def _lattice(scene: dict[str, Any]) -> np.ndarray:
    dx = scene["spacing"]
    lo = np.array(scene["domain"]["lo"], float)
    hi = np.array(scene["domain"]["hi"], float)
    axes = {1: [0], 2: [0, 2], 3: [0, 1, 2]}[scene["dim"]]
    ranges = [np.arange(int(round((hi[k] - lo[k]) / dx))) for k in axes]
    mesh = np.meshgrid(*ranges, indexing="ij")
    x = np.zeros((mesh[0].size, 3))
    for a, k in enumerate(axes):
        x[:, k] = lo[k] + (mesh[a].ravel() + 0.5) * dx
    return x


def _inside(body: dict[str, Any], x: np.ndarray, dim: int) -> np.ndarray:
    shape = body["shape"]
    if shape == "box":
        lo, hi = np.array(body["lo"], float), np.array(body["hi"], float)
        axes = {1: [0], 2: [0, 2], 3: [0, 1, 2]}[dim]
        return np.all((x[:, axes] >= lo[axes]) & (x[:, axes] <= hi[axes]), axis=1)
    if shape == "sphere":
        c = np.array(body["center"], float)
        return np.sum((x - c) ** 2, axis=1) <= body["radius"] ** 2
    if shape == "cylinder":
        c = np.array(body["center"], float)
        ax = int(body["axis"])
        other = [k for k in range(3) if k != ax]
        rr = np.sum((x[:, other] - c[other]) ** 2, axis=1)
        along = x[:, ax] - c[ax]
        return (rr <= body["radius"] ** 2) & (along >= 0) & (along <= body["height"])
    from .voxelize import inside_mesh, read_triangles

    verts, tris = read_triangles(body["file"])
    verts = verts * float(body["scale"]) + np.array(body["offset"], float)
    return inside_mesh(x, verts, tris)


def build_scene(scene: dict[str, Any], *, memory_budget_bytes: float | None = None) -> BuiltScene:
    """Particles, materials and settings of a (validated) scene.

    Parameters
    ----------
    scene
        A scene mapping (validated again here).
    memory_budget_bytes
        Refuse scenes whose estimated memory exceeds this [bytes]; default
        :data:`~sims.sph.scene_checks.DEFAULT_MEMORY_BUDGET_BYTES` (8 GiB).

    Raises
    ------
    NumericalError
        When two bodies claim the same particle sites (initial overlap) or a
        body holds no particle at this spacing.
    RefusedContentError
        When the scene needs more memory than the budget (estimated before
        anything is allocated).
    """
    scene = validate_scene(scene)
    check_memory(scene, memory_budget_bytes)
    mat = materials_of(scene)
    cfg = settings_of(scene)
    dim = scene["dim"]
    dx = scene["spacing"]
    sites = _lattice(scene)
    owner = np.full(len(sites), -1, np.int64)
    for i, b in enumerate(scene["bodies"]):
        inside = _inside(b, sites, dim)
        if not inside.any():
            raise NumericalError(
                f"scene {scene['name']!r}: body {b['name']!r} holds no particle at spacing "
                f"{dx} m (is it outside the domain or thinner than one spacing?)"
            )
        clash = inside & (owner >= 0)
        if clash.any():
            other = scene["bodies"][int(owner[np.flatnonzero(clash)[0]])]["name"]
            raise NumericalError(
                f"scene {scene['name']!r}: initial overlap of bodies {other!r} and "
                f"{b['name']!r} ({int(clash.sum())} shared particle sites); move them apart"
            )
        owner[inside] = i
    keep = owner >= 0
    if scene["air"]["fill"]:
        keep[:] = True
    x = sites[keep]
    own = owner[keep]
    n_fluid = len(x)
    phase = np.full(n_fluid, AIR, np.int8)
    temp = np.full(n_fluid, float(scene["air"]["temperature"]))
    body = np.full(n_fluid, -1, np.int32)
    fixed = np.zeros(n_fluid, bool)
    vel = np.zeros((n_fluid, 3))
    names: list[str] = []
    rigid_index: dict[int, int] = {}
    for i, b in enumerate(scene["bodies"]):
        m = own == i
        phase[m] = PHASES[b["phase"]]
        temp[m] = b["temperature"]
        fixed[m] = b["fixed_temperature"]
        vel[m] = b["velocity"]
        if b["phase"] == "ice" and b["rigid"]:
            rigid_index[i] = len(names)
            names.append(b["name"])
            body[m] = rigid_index[i]
    walls = np.zeros((0, 3))
    d = scene["domain"]
    if d["walls"]:
        walls = box_walls(d["lo"], d["hi"], dx, d["wall_layers"], dim, d["open_top"])
        for k in range(3):
            if d["periodic"][k]:
                raise FormatError("scene: domain.walls and periodic axes cannot be combined")
    nw = len(walls)
    x = np.concatenate([x, walls])
    phase = np.concatenate([phase, np.full(nw, SOLID, np.int8)])
    temp = np.concatenate([temp, np.full(nw, float(scene["air"]["temperature"]))])
    body = np.concatenate([body, np.full(nw, -1, np.int32)])
    fixed = np.concatenate([fixed, np.zeros(nw, bool)])
    vel = np.concatenate([vel, np.zeros((nw, 3))])
    rd = mat.rest_density[phase].copy()
    air = phase == AIR
    rd[air] = rd[air] / np.maximum(1.0 + temp[air] * mat.air_theta, 1e-3)
    mass = rd * dx**dim
    state = ParticleState(
        x=x,
        v=vel,
        e=enthalpy_from_temperature(temp, phase, mat),
        phase=phase,
        body=body,
        body0=body.copy(),
        mass=mass,
        fixed_temperature=fixed,
    )
    return BuiltScene(state, mat, cfg, scene, names)


from .scene_library import (  # noqa: E402  (re-exported)  # noqa: E402
    BUILTIN,
    DESCRIPTIONS,
    dam_break,
    hair_dryer_icicles,
    ice_cube_warm_air,
    ice_partially_submerged,
)

__all__ = [
    "BUILTIN",
    "DESCRIPTIONS",
    "DEFAULTS",
    "BuiltScene",
    "build_scene",
    "dam_break",
    "hair_dryer_icicles",
    "ice_cube_warm_air",
    "ice_partially_submerged",
    "load_scene",
    "materials_of",
    "settings_of",
    "validate_scene",
]

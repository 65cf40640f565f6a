"""The built-in scenes (``cgstore sim scenes``), as plain scene mappings.

Each function returns a scene document for :func:`sims.sph.scenes.validate_scene`
and :func:`sims.sph.scenes.build_scene`; lengths in m, temperatures in degC.
"""

from __future__ import annotations

import math
from typing import Any


def dam_break(
    column_width_m: float = 0.146, resolution: int = 20, tank_widths: float = 4.0, dim: int = 2
) -> dict[str, Any]:
    """Koshizuka & Oka (1996) dam break: a water column L wide, 2L high, in a tank 4L long.

    ``resolution`` is the number of particles across the column width.
    """
    L = column_width_m
    dx = L / resolution
    g = 9.81
    c = 10.0 * math.sqrt(2.0 * g * 2.0 * L)  # ten times the fastest free-fall speed
    hi = [tank_widths * L, L if dim == 3 else 0.0, 3.0 * L]
    return {
        "name": "dam_break" if dim == 2 else "dam_break_3d",
        "dim": dim,
        "spacing": dx,
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": hi, "walls": True, "open_top": True},
        "materials": {"sound_speed": c, "water": {"viscosity": 1e-3}},
        "bodies": [
            {
                "name": "column",
                "phase": "water",
                "shape": "box",
                "lo": [0.0, 0.0, 0.0],
                "hi": [L, hi[1], 2.0 * L],
                "temperature": 20.0,
            }
        ],
        "solver": {
            "pressure_clamp": "all",
            "artificial_viscosity": 0.02,
            "heat": False,
            "density_window": [0.0, 3.0],
        },
        "output": {"steps": 2000, "t_end": 3.0 / math.sqrt(2 * g / L), "frame_every": 50},
    }


def ice_cube_warm_air(spacing: float = 0.01) -> dict[str, Any]:
    """An ice cube (-5 degC, 8 cm) resting on the floor of a 24 cm tank of 30 degC air."""
    return {
        "name": "ice_cube_warm_air",
        "dim": 3,
        "spacing": spacing,
        "domain": {"lo": [0, 0, 0], "hi": [0.24, 0.24, 0.24]},
        "air": {"fill": True, "temperature": 30.0},
        "materials": {"buoyancy_sigma": 0.5},
        "bodies": [
            {
                "name": "cube",
                "phase": "ice",
                "shape": "box",
                "lo": [0.08, 0.08, 0.0],
                "hi": [0.16, 0.16, 0.08],
                "temperature": -5.0,
                "rigid": True,
            }
        ],
        "ambient": {"temperature": 30.0, "width": 2 * spacing, "rate": 5.0},
        "solver": {"density_model": "contrast", "artificial_viscosity": 0.05},
        "output": {"steps": 400, "frame_every": 20},
    }


def water_column(spacing: float = 0.01, **solver: Any) -> dict[str, Any]:
    """A 2-D column of 20 degC water at rest, 0.1 m wide and 0.2 m deep, open at the top.

    The hydrostatic validation case (pressure ``rho g depth``); not a
    :data:`BUILTIN` scene. ``solver`` entries override the solver section.
    """
    return {
        "name": "column",
        "dim": 2,
        "spacing": spacing,
        "domain": {"lo": [0, 0, 0], "hi": [0.1, 0, 0.3], "open_top": True},
        "materials": {"sound_speed": 20.0},
        "bodies": [
            {
                "name": "w",
                "phase": "water",
                "lo": [0, 0, 0],
                "hi": [0.1, 0, 0.2],
                "temperature": 20.0,
            }
        ],
        "solver": {"pressure_clamp": "all", "artificial_viscosity": 0.1, "heat": False, **solver},
    }


def _water_box(name: str, lo: list[float], hi: list[float]) -> dict[str, Any]:
    """A box of 20 degC water (the bath around the partially submerged ice)."""
    return {"name": name, "phase": "water", "shape": "box", "lo": lo, "hi": hi, "temperature": 20.0}


def ice_partially_submerged(spacing: float = 0.01) -> dict[str, Any]:
    """The paper's Fig. 11 experiment: ice held half in water, half in air, both at 20 degC."""
    return {
        "name": "ice_partially_submerged",
        "dim": 3,
        "spacing": spacing,
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.24]},
        "air": {"fill": True, "temperature": 20.0},
        "bodies": [
            {
                "name": "ice",
                "phase": "ice",
                "shape": "box",
                "lo": [0.06, 0.06, 0.06],
                "hi": [0.14, 0.14, 0.18],
                "temperature": -2.0,
            },
            *(
                _water_box(name, lo, hi)
                for name, lo, hi in (
                    ("water_below", [0.0, 0.0, 0.0], [0.2, 0.2, 0.0599]),
                    ("water_around", [0.0, 0.0, 0.06], [0.2, 0.0599, 0.12]),
                    ("water_around2", [0.0, 0.1401, 0.06], [0.2, 0.2, 0.12]),
                    ("water_around3", [0.0, 0.06, 0.06], [0.0599, 0.1401, 0.12]),
                    ("water_around4", [0.1401, 0.06, 0.06], [0.2, 0.1401, 0.12]),
                )
            ),
        ],
        "solver": {"artificial_viscosity": 0.05, "density_model": "contrast"},
        "output": {"steps": 400, "frame_every": 20},
    }


def hair_dryer_icicles(spacing: float = 0.01) -> dict[str, Any]:
    """A hair dryer (60 degC, 1 m/s) blowing along a row of three fixed icicles."""
    bodies = [
        {
            "name": f"icicle{i}",
            "phase": "ice",
            "shape": "cylinder",
            "center": [0.08 + 0.06 * i, 0.1, 0.05],
            "radius": 0.015,
            "height": 0.1,
            "axis": 2,
            "temperature": -5.0,
        }
        for i in range(3)
    ]
    return {
        "name": "hair_dryer_icicles",
        "dim": 3,
        "spacing": spacing,
        "domain": {"lo": [0, 0, 0], "hi": [0.3, 0.2, 0.2]},
        "air": {"fill": True, "temperature": 20.0},
        "bodies": bodies,
        "sources": [
            {
                "position": [0.0, 0.1, 0.1],
                "direction": [1.0, 0.0, 0.0],
                "half_angle_deg": 20.0,
                "range": 0.05,
                "temperature": 60.0,
                "speed": 1.0,
            }
        ],
        "ambient": {"temperature": 20.0, "width": 2 * spacing, "rate": 5.0},
        "solver": {"density_model": "contrast", "artificial_viscosity": 0.05},
        "output": {"steps": 400, "frame_every": 20},
    }


BUILTIN = {
    "ice_cube_warm_air": ice_cube_warm_air,
    "ice_partially_submerged": ice_partially_submerged,
    "hair_dryer_icicles": hair_dryer_icicles,
    "dam_break": dam_break,
}

#: One line per built-in scene, for ``cgstore sim scenes``.
DESCRIPTIONS = {name: (fn.__doc__ or "").strip().splitlines()[0] for name, fn in BUILTIN.items()}

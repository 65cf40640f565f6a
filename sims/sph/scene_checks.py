"""Range checks of scene fields, and the memory a scene needs, before anything is allocated.

A scene file is user input: a NaN spacing passes ``spacing <= 0``, a tiny one
asks for terabytes, ``frame_every = 0`` or a negative ``steps`` never ends.
:func:`check_fields` refuses every number that is not finite or out of its
range, naming the field; :func:`estimate_memory_bytes` counts the particles
and neighbour pairs a scene builds, and :func:`check_memory` refuses a scene
above a budget with the estimate in the message.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from cgstore.formats.errors import FormatError, RefusedContentError

#: Default memory budget of one scene [bytes] (``memory_budget_bytes`` raises it).
DEFAULT_MEMORY_BUDGET_BYTES = 8 << 30
#: Bytes per particle of the solver state (positions, velocities, enthalpy, ...).
STATE_BYTES_PER_PARTICLE = 320
#: Bytes per neighbour pair (two indices, distance, kernel value and gradient).
BYTES_PER_PAIR = 48
#: Bytes per lattice site while the scene is built (coordinates, owner, masks).
BYTES_PER_SITE = 64
MAX_WALL_LAYERS = 64
MAX_STEPS = 10**9

# (path, low, high, low_open): numbers that must lie in a range; None = unbounded
_RANGES: tuple[tuple[str, float | None, float | None, bool], ...] = (
    ("spacing", 0.0, None, True),
    ("h_force_factor", 0.0, 20.0, True),
    ("h_heat_factor", 0.0, 20.0, True),
    ("domain.wall_layers", 0, MAX_WALL_LAYERS, False),
    ("solver.dt", 0.0, None, True),
    ("solver.cfl", 0.0, 10.0, True),
    ("solver.force_limit", 0.0, None, True),
    ("solver.viscous_limit", 0.0, None, True),
    ("solver.heat_limit", 0.0, None, True),
    ("solver.dt_min", 0.0, None, True),
    ("solver.dt_max", 0.0, None, True),
    ("solver.settle_steps", 0, MAX_STEPS, False),
    ("output.steps", 0, MAX_STEPS, False),
    ("output.t_end", 0.0, None, True),
    ("output.frame_every", 1, MAX_STEPS, False),
)
_INTEGERS = ("domain.wall_layers", "solver.settle_steps", "output.steps", "output.frame_every")


def _numbers(value: Any, path: str) -> Iterator[tuple[str, float]]:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return
    if isinstance(value, int | float):
        yield path, value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _numbers(v, f"{path}.{k}" if path else str(k))
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            yield from _numbers(v, f"{path}[{i}]")


def _get(scene: dict[str, Any], path: str) -> Any:
    node: Any = scene
    for part in path.split("."):
        node = node[part]
    return node


def check_fields(scene: dict[str, Any]) -> None:
    """Refuse a (defaults-filled) scene with a non-finite or out-of-range number.

    Raises
    ------
    FormatError
        Naming the field, its value and the allowed range.

    Examples
    --------
    >>> try:
    ...     check_fields({"spacing": float("nan")})
    ... except FormatError as exc:
    ...     print(exc)
    scene: spacing must be a finite number, found nan
    """
    for path, value in _numbers(scene, ""):
        if not math.isfinite(value):
            raise FormatError(f"scene: {path} must be a finite number, found {value!r}")
    for path, low, high, low_open in _RANGES:
        try:
            value = _get(scene, path)
        except (KeyError, TypeError):
            continue
        if value is None:
            continue
        if path in _INTEGERS and (isinstance(value, bool) or value != int(value)):
            raise FormatError(f"scene: {path} must be an integer, found {value!r}")
        too_low = low is not None and (value <= low if low_open else value < low)
        too_high = high is not None and value > high
        if too_low or too_high:
            lo_txt = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
            hi_txt = "" if high is None else f"<= {high:g}"
            allowed = " and ".join(t for t in (lo_txt, hi_txt) if t)
            raise FormatError(f"scene: {path} must be {allowed}, found {value!r}")
    window = scene.get("solver", {}).get("density_window")
    if window is not None and not 0 <= window[0] < window[1]:
        raise FormatError(
            f"scene: solver.density_window must be [low, high] with 0 <= low < high, "
            f"found {window!r}"
        )
    for i, body in enumerate(scene.get("bodies", [])):
        for key in ("radius", "height", "scale"):
            if body.get(key) is not None and body[key] <= 0:
                raise FormatError(f"scene: bodies[{i}].{key} must be > 0, found {body[key]!r}")


def _axes(dim: int) -> list[int]:
    return {1: [0], 2: [0, 2], 3: [0, 1, 2]}[dim]


def estimate_memory_bytes(scene: dict[str, Any]) -> tuple[float, float]:
    """(bytes, particles) a scene needs: lattice, walls, state and neighbour pairs.

    An estimate from the domain, spacing, wall layers and support radius
    (no allocation): within a small factor of what a run holds.
    """
    dx = float(scene["spacing"])
    dim = int(scene["dim"])
    lo, hi = scene["domain"]["lo"], scene["domain"]["hi"]
    counts = [max(1.0, round((hi[k] - lo[k]) / dx)) for k in _axes(dim)]
    sites = math.prod(counts)
    layers = int(scene["domain"]["wall_layers"]) if scene["domain"]["walls"] else 0
    walls = math.prod(c + 2 * layers for c in counts) - sites
    particles = sites + walls  # an upper bound: every site may be filled (air fill)
    h = float(scene["h_force_factor"])
    unit_ball = {1: 2.0, 2: math.pi, 3: 4.0 / 3.0 * math.pi}[dim]
    neighbours = unit_ball * h**dim
    total = sites * BYTES_PER_SITE + particles * (
        STATE_BYTES_PER_PARTICLE + neighbours * BYTES_PER_PAIR
    )
    return float(total), float(particles)


def check_memory(scene: dict[str, Any], budget_bytes: float | None = None) -> float:
    """The estimate of :func:`estimate_memory_bytes`, or a refusal above ``budget_bytes``."""
    budget = DEFAULT_MEMORY_BUDGET_BYTES if budget_bytes is None else float(budget_bytes)
    need, particles = estimate_memory_bytes(scene)
    if need > budget:
        raise RefusedContentError(
            f"scene {scene.get('name', 'scene')!r}: needs about {need / 2**30:.3g} GiB "
            f"({particles:.3g} particles at spacing {scene['spacing']:g} m), more than the "
            f"memory budget of {budget / 2**30:.3g} GiB; raise the spacing, or raise the "
            "budget (memory_budget_bytes=..., `cgstore sim run --memory-budget GIB`)"
        )
    return need

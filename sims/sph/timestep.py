"""Adaptive time step: the smallest of the acoustic CFL, force, viscous and heat limits.

``dt = min(cfl h_F / (c_max + |v|_max),  force * sqrt(h_F / |a|_max),
viscous * h_F^2 / nu_max,  heat * h_H^2 / (dim alpha_max))``, clipped to
``[dt_min, dt_max]``; ``nu = mu / rho0`` and ``alpha = k / (rho0 c)`` are
taken over the phases present (air is usually the most diffusive). A fixed
``dt`` replaces all of it when the scene asks for one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimeStepLimits:
    """Coefficients of the limits (dimensionless) and bounds (s)."""

    cfl: float = 0.4
    force: float = 0.25
    viscous: float = 0.125
    heat: float = 0.1
    dt_min: float = 1e-9
    dt_max: float = float("inf")


def time_step(
    *,
    h_force: float,
    h_heat: float,
    sound_speed_max: float,
    speed_max: float,
    accel_max: float,
    nu_max: float,
    alpha_max: float,
    limits: TimeStepLimits,
    dynamics: bool = True,
    dim: int = 3,
) -> tuple[float, str]:
    """The adaptive time step (s) and the name of the limit that set it.

    Examples
    --------
    >>> time_step(h_force=0.01, h_heat=0.01, sound_speed_max=10.0, speed_max=0.0,
    ...           accel_max=9.81, nu_max=1e-6, alpha_max=1e-7, limits=TimeStepLimits())
    (0.0004, 'acoustic')
    """
    cands = {}
    if dynamics:
        cands["acoustic"] = limits.cfl * h_force / max(sound_speed_max + speed_max, 1e-300)
        if accel_max > 0.0:
            cands["force"] = limits.force * np.sqrt(h_force / accel_max)
        if nu_max > 0.0:
            cands["viscous"] = limits.viscous * h_force**2 / nu_max
    if alpha_max > 0.0:
        cands["heat"] = limits.heat * h_heat**2 / (dim * alpha_max)
    name, dt = "dt_max", limits.dt_max
    for k, v in cands.items():
        if v < dt:
            name, dt = k, float(v)
    if dt < limits.dt_min:
        name, dt = name + " (dt_min)", limits.dt_min
    return float(dt), name

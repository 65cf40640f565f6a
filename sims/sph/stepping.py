"""Small numba passes of a step: finiteness, density window, speed check, integration.

Serial loops (no thread start-up) over the particle arrays, used by
:class:`sims.sph.solver.Solver`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .state import AIR, SOLID

_QUANTITIES = ("position", "velocity", "specific enthalpy", "acceleration")


@njit(cache=True)
def _first_bad(x, v, e, a):
    """First particle with a non-finite value and which (0 x, 1 v, 2 e, 3 a); (-1, 4) if none."""
    for i in range(x.shape[0]):
        q = 4
        for k in range(3):
            if not np.isfinite(x[i, k]):
                q = 0
            elif q > 1 and not np.isfinite(v[i, k]):
                q = 1
            elif q > 3 and not np.isfinite(a[i, k]):
                q = 3
        if q > 2 and not np.isfinite(e[i]):
            q = 2
        if q < 4:
            return i, q
    return -1, 4


@njit(cache=True)
def _material_arrays(phase, temp, rest_density, sound_speed, theta, rd, c):
    for i in range(phase.shape[0]):
        ph = phase[i]
        r = rest_density[ph]
        if ph == AIR and theta != 0.0:
            den = 1.0 + temp[i] * theta
            if den < 1e-3:
                den = 1e-3
            r = r / den
        rd[i] = r
        c[i] = sound_speed[ph]


@njit(cache=True)
def _density_violations(rho, rd, phase, interface, lo, hi):
    count = 0
    first = -1
    for i in range(rho.shape[0]):
        if phase[i] == SOLID or interface[i]:
            continue
        ratio = rho[i] / rd[i] if rd[i] > 0.0 else 0.0
        if ratio < lo or ratio > hi:
            if first < 0:
                first = i
            count += 1
    return count, first


@njit(cache=True)
def _fastest(v, a, dt, mob):
    best = -1
    vmax = 0.0
    for i in range(v.shape[0]):
        if not mob[i]:
            continue
        s2 = 0.0
        for k in range(3):
            u = v[i, k] + dt * a[i, k]
            s2 += u * u
        if s2 > vmax or best < 0:
            vmax = s2
            best = i
    return best, np.sqrt(vmax)


@njit(cache=True)
def _extremes(v, a, mob, asleep, phase):
    """Max squared speed and acceleration of awake mobile particles, and phases present."""
    v2 = 0.0
    a2 = 0.0
    present = np.zeros(4, np.bool_)
    any_mobile = False
    for i in range(v.shape[0]):
        if phase[i] != SOLID:
            present[phase[i]] = True
        if not mob[i] or asleep[i]:
            continue
        any_mobile = True
        s2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        q2 = a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1] + a[i, 2] * a[i, 2]
        if s2 > v2:
            v2 = s2
        if q2 > a2:
            a2 = q2
    return v2, a2, present, any_mobile


@njit(cache=True)
def _kick_drift(x, v, a, dt, move, asleep, sleeping):
    for i in range(x.shape[0]):
        if not move[i]:
            continue
        if sleeping and asleep[i]:
            v[i, 0] = 0.0
            v[i, 1] = 0.0
            v[i, 2] = 0.0
            continue
        for k in range(3):
            v[i, k] += dt * a[i, k]
            x[i, k] += dt * v[i, k]

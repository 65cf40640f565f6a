"""Sleeping particles: skip force and heat work where nothing happens.

Two levels. A particle is in *thermal equilibrium* when it and every
neighbour have all their neighbours within ``temp_eps`` (degC): its heat
rate is skipped, even while it moves. A particle is *calm* when, in addition, its speed is below
``speed_eps`` (m/s) and its last acceleration below ``accel_eps`` (m/s^2; a
particle passing through zero velocity in a moving flow is not at rest); it
*sleeps* when it and all of its neighbours are calm:
its acceleration is then zero as well (gravity is balanced by pressure at
rest), its velocity is set to zero and it does not move. Any neighbour that
moves or warms wakes it at the next step, because calmness is re-evaluated
from the current state every step (so a resumed run sleeps exactly as the
uninterrupted one). Density and neighbour search still cover every particle,
since awake neighbours need them.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .state import SOLID


@njit(cache=True, parallel=True)
def _calm(v, a, temp, phase, fixed, start, index, speed_eps2, accel_eps2, temp_eps, out, thermal):
    for i in prange(v.shape[0]):
        if phase[i] == SOLID:
            out[i] = True
            thermal[i] = False
            continue
        eq = not fixed[i]
        for s in range(start[i], start[i + 1]):
            j = index[s]
            if phase[j] != SOLID and abs(temp[j] - temp[i]) >= temp_eps:
                eq = False
                break
        thermal[i] = eq
        s2 = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
        q2 = a[i, 0] ** 2 + a[i, 1] ** 2 + a[i, 2] ** 2
        out[i] = eq and s2 < speed_eps2 and q2 < accel_eps2


@njit(cache=True, parallel=True)
def _asleep(calm, phase, fixed, start, index, out):
    for i in prange(calm.shape[0]):
        ok = calm[i] and phase[i] != SOLID and not fixed[i]
        if ok:
            for s in range(start[i], start[i + 1]):
                if not calm[index[s]]:
                    ok = False
                    break
        out[i] = ok


def sleeping_mask(
    v: np.ndarray,
    accel: np.ndarray,
    temperature: np.ndarray,
    phase: np.ndarray,
    fixed: np.ndarray,
    start: np.ndarray,
    index: np.ndarray,
    speed_eps: float,
    temp_eps: float,
    accel_eps: float = 1e-2,
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean (n,) masks: particles that sleep, and those in thermal equilibrium."""
    n = len(v)
    calm = np.empty(n, np.bool_)
    thermal = np.empty(n, np.bool_)
    _calm(
        v,
        accel,
        temperature,
        phase,
        fixed,
        start,
        index,
        speed_eps * speed_eps,
        accel_eps * accel_eps,
        temp_eps,
        calm,
        thermal,
    )
    out = np.empty(n, np.bool_)
    _asleep(calm, phase, fixed, start, index, out)
    # heat is skipped only where the neighbours are in equilibrium too (two rings)
    thermal2 = np.empty(n, np.bool_)
    _asleep(thermal | (phase == SOLID), phase, fixed, start, index, thermal2)
    return out, thermal2

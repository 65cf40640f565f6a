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
from the current state every step (the last accelerations are part of the
checkpoint, so a resumed run sleeps exactly as the uninterrupted one).
Density and neighbour search still cover every particle, since awake
neighbours need them. Particles of rigid bodies never sleep (the body's
force is the sum over all of its particles); they may skip heat work.

"At rest" is relative to the noise floor of a resting WCSPH fluid, not to
zero: a tank of resting air at a few particles per support radius keeps
jittering (acoustic modes, lattice noise) at speeds of ~1e-2 sqrt(|g| h_F)
and accelerations of ~0.05-0.2 |g| (measured on the ice-cube-in-warm-air
scene, see ``tests/sims/sph/test_sph_sleeping.py``). The solver therefore
gives the thresholds in units of ``sqrt(|g| h_F)`` and ``|g|``
(:class:`sims.sph.solver.SolverSettings`), and absolute thresholds near zero
(the first version's 1e-4 m/s, 1e-2 m/s^2) never let moving air sleep.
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
def _asleep(calm, phase, fixed, body, start, index, out):
    for i in prange(calm.shape[0]):
        ok = calm[i] and phase[i] != SOLID and not fixed[i] and body[i] < 0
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
    body: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean (n,) masks: particles that sleep, and those in thermal equilibrium.

    ``speed_eps`` (m/s), ``temp_eps`` (degC) and ``accel_eps`` (m/s^2) are
    absolute here; ``body`` (n,) marks rigid-body particles (>= 0), which never sleep.
    """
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
    free = np.full(n, -1, np.int32)
    _asleep(calm, phase, fixed, free if body is None else body, start, index, out)
    # heat is skipped only where the neighbours are in equilibrium too (two rings)
    thermal2 = np.empty(n, np.bool_)
    _asleep(thermal | (phase == SOLID), phase, fixed, free, start, index, thermal2)
    return out, thermal2

"""Sleeping particles: skip force and heat work where nothing happens.

A particle is *calm* when its speed is below ``speed_eps`` (m/s) and every
neighbour within the heat radius differs from it by less than ``temp_eps``
(degC). It *sleeps* when it and all of its neighbours are calm: its
acceleration and heat rate are then zero (gravity is balanced by pressure at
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
def _calm(v, temp, phase, start, index, speed_eps2, temp_eps, out):
    for i in prange(v.shape[0]):
        if phase[i] == SOLID:
            out[i] = True
            continue
        s2 = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
        ok = s2 < speed_eps2
        if ok:
            for s in range(start[i], start[i + 1]):
                j = index[s]
                if phase[j] != SOLID and abs(temp[j] - temp[i]) >= temp_eps:
                    ok = False
                    break
        out[i] = ok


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
    temperature: np.ndarray,
    phase: np.ndarray,
    fixed: np.ndarray,
    start: np.ndarray,
    index: np.ndarray,
    speed_eps: float,
    temp_eps: float,
) -> np.ndarray:
    """Boolean (n,) mask of the particles that sleep this step."""
    n = len(v)
    calm = np.empty(n, np.bool_)
    _calm(v, temperature, phase, start, index, speed_eps * speed_eps, temp_eps, calm)
    out = np.empty(n, np.bool_)
    _asleep(calm, phase, fixed, start, index, out)
    return out

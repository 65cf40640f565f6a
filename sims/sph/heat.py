"""Heat conduction between particles of every phase (paper Sec. 5.1, 6.2).

Two discretisations are offered:

``"cleary_monaghan"`` (default)
    ``de_i/dt = sum_j m_j / (rho_i rho_j) * 4 k_i k_j / (k_i + k_j) * (T_i - T_j) * F_ij``
    with ``F_ij = r_ij . grad_i W / (r_ij^2 + eta^2)`` (Cleary & Monaghan 1999).
    The pair term is antisymmetric, so ``sum_i m_i e_i`` is conserved to
    round-off in a closed box, and the harmonic mean of the conductivities
    gives the right flux across an interface between phases (the contact
    temperature of two bodies is the effusivity-weighted mean). This is why it
    is the default: Eq. 1 with a per-particle diffusivity is neither
    conservative nor correct at ice/water/air interfaces.
``"paper"``
    Eq. 1, ``dT_i/dt = alpha_i sum_j m_j / rho_j (T_j - T_i) lap W``, with the
    Laplacian of the kernel replaced by ``-2 F_ij`` (Brookshaw), written as a
    rate of specific enthalpy ``de_i/dt = c_i dT_i/dt``.

Wall particles are adiabatic; particles with a fixed temperature feed heat
into their neighbours but do not change.
"""

from __future__ import annotations

import math

from numba import njit, prange

from .grid import min_image
from .kernels import ETA2, dw_cubic
from .state import ICE, SOLID, WATER

HEAT_MODELS = ("cleary_monaghan", "paper")


@njit(cache=True, parallel=True)
def heat_rate(
    x,
    box,
    start,
    index,
    mass,
    rho,
    temp,
    phase,
    e,
    conductivity,
    capacity,
    latent,
    h,
    sigma,
    fixed,
    sleeping,
    model,
    out,
):
    """Rate of specific enthalpy de/dt (W/kg) of every particle into ``out`` (n,)."""
    n = x.shape[0]
    eta2 = ETA2 * h * h
    h2 = h * h
    for i in prange(n):
        out[i] = 0.0
        pi = phase[i]
        if pi == SOLID or fixed[i] or sleeping[i]:
            continue
        ki = conductivity[pi]
        acc = 0.0
        for s in range(start[i], start[i + 1]):
            j = index[s]
            if j == i or phase[j] == SOLID:
                continue
            d0 = min_image(x[i, 0] - x[j, 0], box[0])
            d1 = min_image(x[i, 1] - x[j, 1], box[1])
            d2 = min_image(x[i, 2] - x[j, 2], box[2])
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 >= h2:
                continue
            r = math.sqrt(r2)
            f = r * dw_cubic(r, h, sigma) / (r2 + eta2)
            kj = conductivity[phase[j]]
            if model == 0:
                if ki + kj > 0.0:
                    acc += mass[j] / rho[j] * 4.0 * ki * kj / (ki + kj) * (temp[i] - temp[j]) * f
            else:
                acc += mass[j] / rho[j] * (temp[i] - temp[j]) * 2.0 * f
        if model == 0:
            out[i] = acc / rho[i]
        else:
            # Eq. 1: alpha_i * lap T, times the heat capacity of the current state
            c = capacity[pi]
            if pi == ICE or pi == WATER:
                c = capacity[ICE] if e[i] < 0.5 * latent else capacity[WATER]
            alpha = ki / (rho[i] * c) if rho[i] > 0.0 else 0.0
            out[i] = c * alpha * acc

"""WCSPH density, pressure and accelerations (paper Eq. 2-8, Akinci 2012 walls).

Density is a kernel sum over fluid/ice neighbours plus wall particles, whose
contribution is ``rho0_i * V_b * W``. With ``density_model="contrast"``
(Solenthaler & Pajarola 2008) a neighbour of another phase counts with its
volume at the particle's own rest density, ``m_j rho0_i / rho0_j W``, which
removes the spurious interface pressure of air next to ice or water (a
density ratio of 10); ``"mass"`` is the plain sum the paper uses with its
Eq. 6 clamp (Akinci et al. 2012: ``V_b`` is the
volume of a wall particle, ``1 / sum_b' W_bb'``). Pressure is Eq. 3,
``p = k (rho - rho0)`` with ``k = c^2``, and Eq. 6 clamps it to ``>= 0``
where asked: on interface particles (a neighbour of another phase; the
paper's choice) or everywhere (free surfaces of water-only scenes, the usual
WCSPH clamp). The air rest density follows the temperature (Eq. 7).

Accelerations: Eq. 2 pressure ``-sum_j m_j (p_i + p_j) / (rho_i rho_j) grad W``
(symmetric, momentum conserving). Eq. 2 as printed (after Mueller et al. 2003)
carries a factor 1/2 and so approximates only half of ``grad p / rho`` (the
sum form ``sum_j V_j (p_i + p_j) grad W`` is ``grad p`` already); without the
1/2 a resting column carries its hydrostatic pressure ``rho g depth``
(tested), and for equal densities it is the usual
``p_i / rho_i^2 + p_j / rho_j^2`` form. Walls mirror the particle's own pressure
(``-2 Psi_b p_i / rho_i^2 grad W``, the fluid term with ``p_j = p_i``); Eq. 5
viscosity with averaged ``mu`` and the Laplacian written in Morris' form
``sum_j m_j (mu_i + mu_j) / (rho_i rho_j) F_ij v_ij``; optional Monaghan
artificial viscosity (``alpha``) for stability at coarse resolution; gravity;
Eq. 8 buoyancy for air,
``sigma / (T_max - T_i)`` upward (T clamped one degree below ``T_max``).
Pairs inside the same rigid body are skipped (their forces cancel).

Rigid-body contacts (ice against walls, ice body against ice body) use the
same machinery: the wall's Akinci density contribution and the other body's
particles raise the density, hence the pressure, of the ice particles that
approach, and the pressure force pushes them apart (no tunnelling while a
step moves less than a support radius, which the solver enforces). Alone
this contact is elastic (a dropped cube bounces forever), so pairs of a
rigid-body particle with a wall particle or with a particle of *another*
body take the Monaghan term with ``alpha_contact`` instead of ``alpha``: a
dashpot on the approaching normal velocity only, which sets the restitution
(symmetric, so momentum is conserved between bodies).
"""

from __future__ import annotations

import math

from numba import njit, prange

from .grid import min_image
from .kernels import ETA2, w_cubic
from .state import AIR, SOLID

CLAMPS = {"none": 0, "interface": 1, "all": 2}


@njit(cache=True, parallel=True)
def density_pressure(
    x,
    box,
    start,
    index,
    mass,
    phase,
    rest_density,
    boundary_volume,
    stiffness,
    h,
    sigma,
    clamp,
    rho,
    p,
    interface,
    contrast,
):
    """SPH density (kg/m^3), pressure (Pa) and interface flag of every particle.

    ``rest_density`` and ``stiffness`` are per particle (n,), already including Eq. 7.
    """
    n = x.shape[0]
    h2 = h * h
    for i in prange(n):
        pi = phase[i]
        if pi == SOLID:
            rho[i] = rest_density[i]
            p[i] = 0.0
            interface[i] = False
            continue
        acc = 0.0
        itf = False
        for s in range(start[i], start[i + 1]):
            j = index[s]
            d0 = min_image(x[i, 0] - x[j, 0], box[0])
            d1 = min_image(x[i, 1] - x[j, 1], box[1])
            d2 = min_image(x[i, 2] - x[j, 2], box[2])
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 >= h2:
                continue
            w = w_cubic(math.sqrt(r2), h, sigma)
            pj = phase[j]
            if pj == SOLID:
                acc += rest_density[i] * boundary_volume[j] * w
            elif pj != pi:
                itf = True
                if contrast:
                    # Solenthaler & Pajarola 2008: a neighbour of another phase counts
                    # with its volume at this particle's rest density
                    acc += mass[j] * rest_density[i] / rest_density[j] * w
                else:
                    acc += mass[j] * w
            else:
                acc += mass[j] * w
        rho[i] = acc
        interface[i] = itf
        pr = stiffness[i] * (acc - rest_density[i])
        if pr < 0.0 and (clamp == 2 or (clamp == 1 and itf)):
            pr = 0.0
        p[i] = pr


@njit(cache=True, parallel=True)
def accelerations(
    x,
    v,
    box,
    start,
    index,
    mass,
    phase,
    body,
    rho,
    p,
    rest_density,
    boundary_volume,
    viscosity,
    sound_speed,
    temp,
    h,
    sigma,
    gravity,
    alpha_visc,
    alpha_contact,
    wall_viscosity,
    buoyancy_sigma,
    t_max,
    mobile,
    sleeping,
    out,
):
    """Acceleration (m/s^2) of every particle into ``out`` (n, 3); zero if not mobile."""
    n = x.shape[0]
    h2 = h * h
    eta2 = ETA2 * h2
    inv_h = 1.0 / h
    # dW/dr / r = sigma (18 q - 12) / h^2 for q <= 1/2, -6 sigma (1 - q)^2 / (h r) beyond
    c_in = sigma * inv_h * inv_h
    c_out = -6.0 * sigma * inv_h
    for i in prange(n):
        out[i, 0] = 0.0
        out[i, 1] = 0.0
        out[i, 2] = 0.0
        if not mobile[i] or sleeping[i]:
            continue
        pi = phase[i]
        bi = body[i]
        rhoi = rho[i]
        if rhoi <= 0.0:
            continue
        a0 = gravity[0]
        a1 = gravity[1]
        a2 = gravity[2]
        inv_rhoi = 1.0 / rhoi
        pi_p = p[i]
        pri = pi_p * inv_rhoi * inv_rhoi
        mui = viscosity[pi]
        ci = sound_speed[i]
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        vi0 = v[i, 0]
        vi1 = v[i, 1]
        vi2 = v[i, 2]
        # rigid ice against a wall: the contact damping replaces alpha
        aw = alpha_contact if bi >= 0 else alpha_visc
        # viscosity towards a wall at rest (Morris form with mu_j = mu_i)
        wall_mu = wall_viscosity * 2.0 * mui * inv_rhoi * inv_rhoi
        for s in range(start[i], start[i + 1]):
            j = index[s]
            if j == i:
                continue
            if bi >= 0 and body[j] == bi:
                continue
            d0 = min_image(xi0 - x[j, 0], box[0])
            d1 = min_image(xi1 - x[j, 1], box[1])
            d2 = min_image(xi2 - x[j, 2], box[2])
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 >= h2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            q = r * inv_h
            if q <= 0.5:
                dw = c_in * (18.0 * q - 12.0)  # grad_i W = dw * d
            else:
                t = 1.0 - q
                dw = c_out * t * t / r
            inv_e = 1.0 / (r2 + eta2)
            pj = phase[j]
            if pj == SOLID:
                psi = rest_density[i] * boundary_volume[j]
                # pressure mirrored from the particle itself (rho_j = rho_i) plus the
                # hydrostatic rise to the wall particle (Adami et al. 2012 with the
                # particle as its only fluid neighbour): p_j = p_i + rho_i g . (x_j - x_i)
                gd = gravity[0] * d0 + gravity[1] * d1 + gravity[2] * d2
                fp = -psi * (2.0 * pri - gd * inv_rhoi)
                fv = psi * wall_mu * r2 * dw * inv_e
                vr = vi0 * d0 + vi1 * d1 + vi2 * d2
                if aw > 0.0 and vr < 0.0:
                    fp += psi * aw * ci * h * vr * inv_e * inv_rhoi
                a0 += fp * dw * d0 + fv * vi0
                a1 += fp * dw * d1 + fv * vi1
                a2 += fp * dw * d2 + fv * vi2
                continue
            rhoj = rho[j]
            if rhoj <= 0.0:
                continue
            mj = mass[j]
            m_rr = mj * inv_rhoi / rhoj
            fp = -m_rr * (pi_p + p[j])
            u0 = vi0 - v[j, 0]
            u1 = vi1 - v[j, 1]
            u2 = vi2 - v[j, 2]
            vr = u0 * d0 + u1 * d1 + u2 * d2
            if vr < 0.0:
                # two rigid bodies in contact: the contact damping replaces alpha (symmetric)
                av = alpha_contact if (bi >= 0 and body[j] >= 0) else alpha_visc
                if av > 0.0:
                    cij = 0.5 * (ci + sound_speed[j])
                    fp += mj * av * cij * h * vr * inv_e / (0.5 * (rhoi + rhoj))
            fv = m_rr * (mui + viscosity[pj]) * r2 * dw * inv_e
            a0 += fp * dw * d0 + fv * u0
            a1 += fp * dw * d1 + fv * u1
            a2 += fp * dw * d2 + fv * u2
        if pi == AIR and buoyancy_sigma != 0.0:
            t = temp[i]
            if t > t_max - 1.0:
                t = t_max - 1.0
            b = buoyancy_sigma / (t_max - t)
            # "upward" is against gravity
            gn = (gravity[0] ** 2 + gravity[1] ** 2 + gravity[2] ** 2) ** 0.5
            if gn > 0.0:
                a0 -= b * gravity[0] / gn
                a1 -= b * gravity[1] / gn
                a2 -= b * gravity[2] / gn
        out[i, 0] = a0
        out[i, 1] = a1
        out[i, 2] = a2

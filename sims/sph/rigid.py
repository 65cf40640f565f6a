"""Rigid ice bodies: forces and torques summed over their particles (paper Sec. 5.3).

An ice particle of a rigid body feels the same SPH forces as a water
particle (pairs inside its own body are skipped). Each step the body's mass,
centre of mass and world inertia tensor are recomputed from its *current*
particles (melted particles have left it), the summed force ``F = sum m_i a_i``
and torque ``tau = sum (x_i - c) x m_i a_i`` update the linear and angular
velocity (Euler's equations, symplectic Euler), and the particles are moved
rigidly: translated with the body and rotated about its centre by
``omega dt`` (Rodrigues). The per-body state is only ``(v, omega)``; the
geometry lives in the particle positions.
"""

from __future__ import annotations

import numpy as np


def _rotation(axis_angle: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(axis_angle))
    if theta < 1e-300:
        return np.eye(3)
    k = axis_angle / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def step_bodies(
    x: np.ndarray,
    v: np.ndarray,
    accel: np.ndarray,
    mass: np.ndarray,
    body: np.ndarray,
    body_state: np.ndarray,
    dt: float,
    spacing: float,
    dim: int = 3,
) -> None:
    """Advance every rigid body by ``dt`` (s), in place.

    Parameters
    ----------
    x, v, accel
        (n, 3) positions (m), velocities (m/s), accelerations (m/s^2).
    mass
        (n,) kg.
    body
        (n,) current body of each particle (-1: none).
    body_state
        (nbodies, 6) linear velocity (m/s) and angular velocity (rad/s) per body.
    spacing
        Particle spacing (m); each particle adds ``m spacing^2 / 6`` of its own
        inertia so one-particle and flat bodies stay invertible.
    dim
        2: motion stays in the x-z plane (rotation about y only); 1: no rotation.
    """
    for b in range(body_state.shape[0]):
        sel = np.flatnonzero(body == b)
        if sel.size == 0:
            body_state[b] = 0.0
            continue
        m = mass[sel]
        mtot = float(m.sum())
        c = (m[:, None] * x[sel]).sum(axis=0) / mtot
        r = x[sel] - c
        f = m[:, None] * accel[sel]
        force = f.sum(axis=0)
        torque = np.cross(r, f).sum(axis=0)
        r2 = (r * r).sum(axis=1)
        inertia = (m * (r2 + spacing**2 / 6.0)).sum() * np.eye(3) - (
            m[:, None, None] * r[:, :, None] * r[:, None, :]
        ).sum(axis=0)
        vel = body_state[b, :3] + dt * force / mtot
        omega = body_state[b, 3:]
        rhs = torque - np.cross(omega, inertia @ omega)
        omega = omega + dt * np.linalg.lstsq(inertia, rhs, rcond=None)[0]
        if dim == 2:
            vel[1] = 0.0
            omega[[0, 2]] = 0.0
        elif dim == 1:
            vel[1:] = 0.0
            omega[:] = 0.0
        body_state[b, :3] = vel
        body_state[b, 3:] = omega
        rot = _rotation(omega * dt)
        c_new = c + vel * dt
        r_new = r @ rot.T
        x[sel] = c_new + r_new
        v[sel] = vel + np.cross(omega, r_new)

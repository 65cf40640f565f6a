"""Latent-heat phase change between ice and water (enthalpy method).

The thermal state of an ice/water particle is its specific enthalpy ``e``
(J/kg), zero for ice at 0 degC::

    e < 0        ice,   T = e / c_ice
    0 <= e <= L  at the melting point, T = 0, melt fraction e / L
    e > L        water, T = (e - L) / c_water

so a particle absorbs the whole latent heat ``L`` at 0 degC before it turns
into water, and gives it back before it freezes: no instantaneous threshold.
The phase flag switches with hysteresis: ice -> water when ``e >= L`` (fully
melted), water -> ice when ``e <= 0`` (fully frozen). A melted particle leaves
its rigid body; a frozen water particle becomes free ice, immobile where it
froze. Air and walls use ``e = c T`` and never change phase.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .state import AIR, ICE, SOLID, WATER, Materials, ParticleState


@njit(cache=True, inline="always")
def _temp_of(e, ph, c, latent):
    if ph == ICE or ph == WATER:
        if e < 0.0:
            return e / c[ICE]
        if e <= latent:
            return 0.0
        return (e - latent) / c[WATER]
    return e / c[ph]


@njit(cache=True)
def temperature_from_enthalpy_nb(e, phase, c, latent, out):
    for i in range(e.shape[0]):
        out[i] = _temp_of(e[i], phase[i], c, latent)


def temperature_from_enthalpy(e: np.ndarray, phase: np.ndarray, mat: Materials) -> np.ndarray:
    """Temperatures (degC) of specific enthalpies ``e`` (J/kg) for phases ``phase``."""
    out = np.empty(len(e))
    temperature_from_enthalpy_nb(
        np.asarray(e, np.float64),
        np.asarray(phase, np.int8),
        mat.heat_capacity,
        mat.latent_heat,
        out,
    )
    return out


def enthalpy_from_temperature(
    temperature: np.ndarray, phase: np.ndarray, mat: Materials
) -> np.ndarray:
    """Specific enthalpy (J/kg) of particles at ``temperature`` (degC).

    Ice at exactly 0 degC gets ``e = 0`` (not yet melting), water at 0 degC
    gets ``e = L`` (fully liquid).

    Examples
    --------
    >>> import numpy as np
    >>> from cgstore.sims.sph.state import Materials
    >>> m = Materials.default()
    >>> enthalpy_from_temperature(np.array([-10.0, 10.0]), np.array([0, 1]), m).round(0)
    array([-20500., 375860.])
    """
    t = np.asarray(temperature, np.float64)
    ph = np.asarray(phase)
    c = mat.heat_capacity
    e = c[ph] * t
    ice = ph == ICE
    water = ph == WATER
    e[ice] = c[ICE] * np.minimum(t[ice], 0.0)
    e[water] = mat.latent_heat + c[WATER] * np.maximum(t[water], 0.0)
    return e


def resting_state(
    x: np.ndarray,
    phase: np.ndarray,
    temperature: np.ndarray,
    mat: Materials,
    dx: float,
    dim: int,
    fixed: np.ndarray | None = None,
) -> ParticleState:
    """Free particles at rest at ``temperature``: the start of a heat-conduction case.

    Parameters
    ----------
    x
        ``(n, 3)`` positions [m].
    phase
        ``(n,)`` phase codes (``ICE``, ``WATER``, ...).
    temperature
        ``(n,)`` temperatures [degC]; the enthalpies are derived from them.
    mat
        Material table (rest densities, heat capacities, latent heat).
    dx
        Particle spacing [m]; a particle's mass is ``rest_density * dx**dim`` [kg].
    dim
        1, 2 or 3.
    fixed
        ``(n,)`` bool, particles held at their temperature (default none).
    """
    n = len(x)
    phase = np.asarray(phase, np.int8)
    return ParticleState(
        x=x,
        v=np.zeros((n, 3)),
        e=enthalpy_from_temperature(temperature, phase, mat),
        phase=phase,
        body=np.full(n, -1),
        body0=np.full(n, -1),
        mass=mat.rest_density[phase] * dx**dim,
        fixed_temperature=np.zeros(n, bool) if fixed is None else fixed,
    )


@njit(cache=True)
def update_phases(e, phase, body, latent):
    """Switch ice <-> water where the enthalpy crossed the latent band; returns #changes."""
    changed = 0
    for i in range(e.shape[0]):
        ph = phase[i]
        if ph == ICE and e[i] >= latent:
            phase[i] = WATER
            body[i] = -1
            changed += 1
        elif ph == WATER and e[i] <= 0.0:
            phase[i] = ICE
            body[i] = -1
            changed += 1
    return changed


def melt_fraction(e: np.ndarray, phase: np.ndarray, mat: Materials) -> np.ndarray:
    """Melted mass fraction (0..1) of ice/water particles, NaN for air and walls."""
    f = np.clip(np.asarray(e) / mat.latent_heat, 0.0, 1.0)
    ph = np.asarray(phase)
    return np.where((ph == AIR) | (ph == SOLID), np.nan, f)

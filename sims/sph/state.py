"""Structure-of-arrays particle state and the per-phase material table.

Phases follow the ``particles`` schema flag table: ice 0, water 1, air 2,
solid 3 (wall boundary particles). The thermal state is the *specific
enthalpy* ``e`` (J/kg) with ice at 0 degC as zero, so latent heat is part of
the state (see :mod:`sims.sph.phase`); temperatures are derived from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
from cgstore.formats.schemas.particles import PHASES

ICE = PHASES["ice"]
WATER = PHASES["water"]
AIR = PHASES["air"]
SOLID = PHASES["solid"]
PHASE_NAMES = {v: k for k, v in PHASES.items()}


@dataclass
class Materials:
    """Material constants per phase, indexed by phase code (arrays of length 4).

    Defaults are the paper's choices where it makes one (air rest density one
    tenth of water, Eq. 7 ``theta = 0.005``) and textbook values otherwise.
    Ice is given the rest density of water by default so all phases share one
    particle size (the paper treats ice particles as water particles for
    forces); pass ``physical=True`` to :meth:`default` for 917 kg/m^3 and air at
    1.2 kg/m^3.

    Attributes
    ----------
    rest_density
        kg m-3 (air: the value at 0 degC, Eq. 7).
    sound_speed
        m s-1; the WCSPH stiffness of Eq. 3 is ``k = c^2``.
    viscosity
        Dynamic viscosity mu, Pa s (Eq. 5).
    conductivity
        W m-1 K-1.
    heat_capacity
        J kg-1 K-1 (ice/water use their own for T<0 / T>0).
    latent_heat
        Melting enthalpy of ice, J kg-1.
    air_theta
        Eq. 7 rate of change of the air rest density, 1/degC.
    buoyancy_sigma
        Eq. 8 constant, here an acceleration scale in m s-2 degC (0 disables).
    t_max
        Eq. 8 maximum temperature of the simulation, degC.
    """

    rest_density: np.ndarray
    sound_speed: np.ndarray
    viscosity: np.ndarray
    conductivity: np.ndarray
    heat_capacity: np.ndarray
    latent_heat: float = 334_000.0
    air_theta: float = 0.005
    buoyancy_sigma: float = 0.0
    t_max: float = 100.0

    @classmethod
    def default(cls, *, physical: bool = False, sound_speed: float = 20.0) -> Materials:
        """The default table; ``sound_speed`` (m/s) applies to ice, water and walls."""
        rho_air = 1.2 if physical else 100.0
        rho_ice = 917.0 if physical else 1000.0
        return cls(
            rest_density=np.array([rho_ice, 1000.0, rho_air, 1000.0]),
            sound_speed=np.array([sound_speed, sound_speed, sound_speed / 2, sound_speed]),
            viscosity=np.array([1.0e-3, 1.0e-3, 1.0e-3 if not physical else 1.8e-5, 0.0]),
            conductivity=np.array([2.22, 0.6, 0.026, 0.0]),
            heat_capacity=np.array([2050.0, 4186.0, 1005.0, 900.0]),
        )

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Materials:
        kw = {}
        for f in fields(cls):
            if f.name in d:
                v = d[f.name]
                kw[f.name] = np.asarray(v, np.float64) if isinstance(v, list) else float(v)
        return cls(**kw)

    def diffusivity(self) -> np.ndarray:
        """Thermal diffusivity k / (rho c) per phase, m^2/s."""
        return self.conductivity / np.maximum(self.rest_density * self.heat_capacity, 1e-300)


@dataclass
class ParticleState:
    """All per-particle arrays (float64 unless noted), n particles.

    Attributes
    ----------
    x, v
        (n, 3) position (m) and velocity (m/s).
    e
        (n,) specific enthalpy, J/kg (ice at 0 degC = 0).
    phase
        (n,) int8 current phase code.
    body
        (n,) int32 rigid body a particle currently belongs to (-1: none).
    body0
        (n,) int32 body at the start (stored as ``body_id``).
    mass
        (n,) kg.
    fixed_temperature
        (n,) bool, temperature held constant (Dirichlet particles).
    boundary_volume
        (n,) m^dim, Akinci volume of wall particles (0 for others).
    rho, p, temperature
        (n,) derived each step: SPH density (kg/m^3), pressure (Pa), degC.
    """

    x: np.ndarray
    v: np.ndarray
    e: np.ndarray
    phase: np.ndarray
    body: np.ndarray
    body0: np.ndarray
    mass: np.ndarray
    fixed_temperature: np.ndarray
    boundary_volume: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rho: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p: np.ndarray = field(default_factory=lambda: np.zeros(0))
    temperature: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    def __post_init__(self) -> None:
        n = self.x.shape[0]
        self.x = np.ascontiguousarray(self.x, np.float64).reshape(n, 3)
        self.v = np.ascontiguousarray(self.v, np.float64).reshape(n, 3)
        self.e = np.ascontiguousarray(self.e, np.float64)
        self.phase = np.ascontiguousarray(self.phase, np.int8)
        self.body = np.ascontiguousarray(self.body, np.int32)
        self.body0 = np.ascontiguousarray(self.body0, np.int32)
        self.mass = np.ascontiguousarray(self.mass, np.float64)
        self.fixed_temperature = np.ascontiguousarray(self.fixed_temperature, np.bool_)
        for name in ("boundary_volume", "rho", "p", "temperature"):
            if getattr(self, name).shape != (n,):
                setattr(self, name, np.zeros(n))
        for name in ("e", "phase", "body", "body0", "mass", "fixed_temperature"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"state array {name!r} has shape {getattr(self, name).shape}")

    def copy(self) -> ParticleState:
        return ParticleState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

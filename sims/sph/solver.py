"""The step loop: neighbours, density/pressure, heat, forces, time step, integration, checks.

One :meth:`Solver.step`:

1. rebuild the uniform-grid neighbour lists (radius ``max(h_F, h_H)``);
2. density and pressure (Eq. 3, 6, 7, Akinci walls), density window check;
3. sleeping mask (optional, :mod:`sims.sph.sleeping`);
4. heat rates (:mod:`sims.sph.heat`) and accelerations (:mod:`sims.sph.forces`);
5. the adaptive (or fixed) time step (:mod:`sims.sph.timestep`);
6. symplectic Euler ("leap-frog") update of fluids, rigid bodies
   (:mod:`sims.sph.rigid`) and enthalpies; heat sources and ambient exchange;
7. ice <-> water phase changes (:mod:`sims.sph.phase`), temperatures;
8. NaN/Inf check naming the first bad particle, its phase and the quantity.

Everything is deterministic (no atomics, fixed summation order), so a run
resumed from a checkpoint repeats the uninterrupted one bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError

from .boundary import boundary_volumes
from .forces import CLAMPS, accelerations, density_pressure
from .grid import Neighbours, build_neighbours
from .heat import HEAT_MODELS, heat_rate
from .kernels import cubic_sigma
from .phase import temperature_from_enthalpy_nb, update_phases
from .rigid import step_bodies
from .sleeping import sleeping_mask
from .sources import Ambient, HairDryer, apply_sources
from .state import AIR, ICE, PHASE_NAMES, SOLID, WATER, Materials, ParticleState
from .stepping import (
    _QUANTITIES,
    _density_violations,
    _extremes,
    _fastest,
    _first_bad,
    _kick_drift,
    _material_arrays,
)
from .timestep import TimeStepLimits, time_step


@dataclass
class SolverSettings:
    """Numerical settings of a run (lengths m, times s, temperatures degC).

    Attributes
    ----------
    dim
        1, 2 (x-z plane) or 3.
    spacing
        Initial particle spacing.
    h_force, h_heat
        Kernel support radii of density/forces (h_F) and heat (h_H).
    dt_fixed
        Fixed time step, or ``None`` for the adaptive one.
    pressure_clamp
        Eq. 6 clamp: ``"interface"`` (paper), ``"all"`` (free-surface WCSPH) or ``"none"``.
    density_model
        ``"mass"`` (plain kernel sum, the paper) or ``"contrast"`` (Solenthaler &
        Pajarola 2008 across phases, see :mod:`sims.sph.forces`).
    artificial_viscosity
        Monaghan alpha (0 disables).
    contact_damping
        Monaghan alpha of rigid-body contacts (ice on walls, ice on another
        body): the dashpot that makes those collisions inelastic
        (:mod:`sims.sph.forces`).
    wall_viscosity
        Factor on the fluid viscosity towards walls (0: free slip).
    heat_model
        ``"cleary_monaghan"`` or ``"paper"`` (Eq. 1).
    dynamics, heat, rigid
        Switch motion, heat conduction and rigid ice bodies on/off.
    density_window
        Allowed ``rho / rho0`` of non-interface particles.
    box, box_origin
        Periods of periodic axes (0: not periodic) and the box's lower corner.
    domain_lo, domain_hi
        The tank (for ambient exchange).
    sleeping, sleep_speed_eps, sleep_temp_eps, sleep_accel_eps
        Sleeping particles and their thresholds: speed in units of
        ``sqrt(|g| h_F)``, temperature in degC, acceleration in units of ``|g|``
        (without gravity: 1 m/s^2 and ``sqrt(h_F)`` m/s); the defaults sit just
        above the jitter of resting WCSPH air (:mod:`sims.sph.sleeping`).
    settle_steps, settle_damping
        Steps of a damped pre-run (heat, sources and phase changes off, the
        clock stopped, velocities multiplied by ``1 - settle_damping`` each
        step) that brings the fluids from the lattice start to hydrostatic
        rest before ``t = 0``; 0 (default) starts from the lattice. Without it
        the air column drops and sloshes (accelerations ~2-3 |g| for the
        first ~0.3 s), so nothing can sleep for a long time.
    threads, parallel_min_particles
        numba threads for the step (default: all), and the particle count
        below which a step runs on one thread (thread start-up costs more
        than it saves on small problems, badly so on a loaded machine).
    """

    dim: int = 3
    spacing: float = 0.01
    h_force: float = 0.02
    h_heat: float = 0.02
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    dt_fixed: float | None = None
    limits: TimeStepLimits = field(default_factory=TimeStepLimits)
    pressure_clamp: str = "interface"
    density_model: str = "mass"
    artificial_viscosity: float = 0.0
    contact_damping: float = 1.0
    wall_viscosity: float = 0.0
    heat_model: str = "cleary_monaghan"
    dynamics: bool = True
    heat: bool = True
    rigid: bool = True
    density_window: tuple[float, float] = (0.1, 3.0)
    box: tuple[float, float, float] = (0.0, 0.0, 0.0)
    box_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    domain_lo: tuple[float, float, float] = (0.0, 0.0, 0.0)
    domain_hi: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sleeping: bool = False
    sleep_speed_eps: float = 0.1
    sleep_temp_eps: float = 1e-3
    sleep_accel_eps: float = 0.3
    dryers: list[HairDryer] = field(default_factory=list)
    ambient: Ambient | None = None
    settle_steps: int = 0
    settle_damping: float = 0.05
    threads: int | None = None
    parallel_min_particles: int = 20_000

    def __post_init__(self) -> None:
        if self.dim not in (1, 2, 3):
            raise ParameterError(f"dim must be 1, 2 or 3, got {self.dim}")
        if self.density_model not in ("mass", "contrast"):
            raise ParameterError("density_model must be 'mass' or 'contrast'")
        if self.pressure_clamp not in CLAMPS:
            raise ParameterError(f"pressure_clamp must be one of {sorted(CLAMPS)}")
        if self.heat_model not in HEAT_MODELS:
            raise ParameterError(f"heat_model must be one of {HEAT_MODELS}")

    @property
    def axes(self) -> list[int]:
        return {1: [0], 2: [0, 2], 3: [0, 1, 2]}[self.dim]


class Solver:
    """An SPH ice/water/air simulation advancing a :class:`ParticleState` in place.

    Parameters
    ----------
    state
        Initial particles (enthalpies set; derived arrays are computed here).
    materials
        Per-phase constants.
    settings
        Numerical settings.
    body_state
        (nbodies, 6) rigid body velocities (m/s, rad/s); zeros by default.
    time, step_count
        Simulated time (s) and steps done (for resumed runs).
    settle
        Run the settings' ``settle_steps`` pre-run now (a resumed run passes False).
    """

    def __init__(
        self,
        state: ParticleState,
        materials: Materials,
        settings: SolverSettings,
        *,
        body_state: np.ndarray | None = None,
        time: float = 0.0,
        step_count: int = 0,
        settle: bool = True,
    ) -> None:
        self.state = state
        self.mat = materials
        self.cfg = settings
        self.time = float(time)
        self.step_count = int(step_count)
        nbodies = int(state.body0.max()) + 1 if state.n and state.body0.max() >= 0 else 0
        self.body_state = (
            np.zeros((nbodies, 6)) if body_state is None else np.asarray(body_state, float)
        )
        self._box = np.asarray(settings.box, np.float64)
        self._box_origin = np.asarray(settings.box_origin, np.float64)
        self._gravity = np.asarray(settings.gravity, np.float64)
        self._sig_f = cubic_sigma(settings.h_force, settings.dim)
        self._sig_h = cubic_sigma(settings.h_heat, settings.dim)
        self._radius = max(settings.h_force, settings.h_heat)
        self._capacity: int | None = None
        n = state.n
        self.accel = np.zeros((n, 3))
        self.heat_rate = np.zeros(n)
        self.interface = np.zeros(n, np.bool_)
        self.asleep = np.zeros(n, np.bool_)
        self.thermal_equilibrium = np.zeros(n, np.bool_)
        # ``accel`` holds the last step's accelerations (sleeping needs them)
        self.accel_valid = False
        self.last_limit = ""
        self.dt = 0.0
        before = numba.get_num_threads()
        numba.set_num_threads(self._threads())
        try:
            state.boundary_volume = boundary_volumes(
                state.x, state.phase, settings.h_force, settings.dim, self._box
            )
            self.refresh()
        finally:
            numba.set_num_threads(before)
        if settle and settings.settle_steps > 0 and settings.dynamics:
            self.settle(settings.settle_steps, settings.settle_damping)

    def settle(self, steps: int, damping: float = 0.05) -> None:
        """Damped pre-run towards hydrostatic rest; the clock and step count are kept.

        Heat conduction, heat sources, ambient exchange and sleeping are off
        meanwhile, so enthalpies and phases stay as built.
        """
        cfg = self.cfg
        saved = (cfg.heat, cfg.dryers, cfg.ambient, cfg.sleeping, self.time, self.step_count)
        cfg.heat, cfg.dryers, cfg.ambient, cfg.sleeping = False, [], None, False
        keep = 1.0 - float(damping)
        try:
            for _ in range(int(steps)):
                self.step()
                self.state.v *= keep
                self.body_state *= keep
        finally:
            cfg.heat, cfg.dryers, cfg.ambient, cfg.sleeping = saved[:4]
            self.time, self.step_count = saved[4], saved[5]
        self.refresh()

    # ------------------------------------------------------------------ pieces

    def _update_temperature(self) -> None:
        s = self.state
        temperature_from_enthalpy_nb(
            s.e, s.phase, self.mat.heat_capacity, self.mat.latent_heat, s.temperature
        )

    def _neighbours(self) -> Neighbours:
        self.nb = build_neighbours(
            self.state.x,
            self._radius,
            self._box,
            self._box_origin,
            self.state.phase != SOLID,
            capacity=self._capacity,
        )
        counts = np.diff(self.nb.start)
        # next step's buffer: 25 % above this step's largest list
        self._capacity = int(counts.max() * 1.25) + 4 if counts.size else None
        return self.nb

    def rest_density(self) -> np.ndarray:
        """Per-particle rest density (kg/m^3) including Eq. 7 for air."""
        s = self.state
        rd = np.empty(s.n)
        c = np.empty(s.n)
        _material_arrays(
            s.phase,
            s.temperature,
            self.mat.rest_density,
            self.mat.sound_speed,
            float(self.mat.air_theta),
            rd,
            c,
        )
        return rd

    def _density(self) -> None:
        s = self.state
        n = s.n
        if getattr(self, "_rd", None) is None or self._rd.shape != (n,):
            self._rd = np.empty(n)
            self._c = np.empty(n)
            self._k = np.empty(n)
        _material_arrays(
            s.phase,
            s.temperature,
            self.mat.rest_density,
            self.mat.sound_speed,
            float(self.mat.air_theta),
            self._rd,
            self._c,
        )
        np.multiply(self._c, self._c, out=self._k)
        density_pressure(
            s.x,
            self._box,
            self.nb.start,
            self.nb.index,
            s.mass,
            s.phase,
            self._rd,
            s.boundary_volume,
            self._k,
            self.cfg.h_force,
            self._sig_f,
            CLAMPS[self.cfg.pressure_clamp],
            s.rho,
            s.p,
            self.interface,
            self.cfg.density_model == "contrast",
        )

    def _check_density(self) -> None:
        s = self.state
        lo, hi = self.cfg.density_window
        count, i = _density_violations(
            s.rho, self._rd, s.phase, self.interface, float(lo), float(hi)
        )
        if count:
            ratio = s.rho[i] / self._rd[i]
            raise NumericalError(
                f"step {self.step_count}, t={self.time:.6g} s: particle {i} "
                f"(phase {PHASE_NAMES[int(s.phase[i])]}) has density {s.rho[i]:.6g} kg/m^3 = "
                f"{ratio:.3g} x rest density, outside the window [{lo}, {hi}] "
                f"({count} particles outside); reduce the time step or raise the sound speed"
            )

    def mobile(self) -> np.ndarray:
        s = self.state
        m = (s.phase == WATER) | (s.phase == AIR)
        if self.cfg.rigid:
            m |= (s.phase == ICE) & (s.body >= 0)
        return m

    def _check_finite(self) -> None:
        s = self.state
        i, q = _first_bad(s.x, s.v, s.e, self.accel)
        if i >= 0:
            raise NumericalError(
                f"step {self.step_count}, t={self.time:.6g} s: particle {i} "
                f"(phase {PHASE_NAMES[int(s.phase[i])]}) has a non-finite "
                f"{_QUANTITIES[q]}; the simulation became unstable "
                "(reduce the time step or check the material constants)"
            )

    def _check_speed(self, dt: float, mob: np.ndarray) -> None:
        """Refuse a step in which a particle would cross a whole kernel support."""
        s = self.state
        i, speed = _fastest(s.v, self.accel, dt, mob)
        if i >= 0 and speed * dt > self.cfg.h_force:
            raise NumericalError(
                f"step {self.step_count}, t={self.time:.6g} s: particle {i} "
                f"(phase {PHASE_NAMES[int(s.phase[i])]}) would move {speed * dt:.3g} m in one "
                f"step, more than the support radius h_F = {self.cfg.h_force:.3g} m "
                f"(velocity {speed:.3g} m/s, dt {dt:.3g} s): the simulation is unstable; "
                "use a smaller (or the adaptive) time step"
            )

    def time_step(self) -> float:
        """The time step (s) the next step will use, from the current accelerations."""
        if self.cfg.dt_fixed is not None:
            self.last_limit = "fixed"
            return float(self.cfg.dt_fixed)
        s = self.state
        v2, a2, mask, any_mobile = _extremes(s.v, self.accel, self.mobile(), self.asleep, s.phase)
        present = np.flatnonzero(mask)
        nu = self.mat.viscosity[present] / np.maximum(self.mat.rest_density[present], 1e-300)
        alpha = self.mat.diffusivity()[present] if self.cfg.heat else np.zeros(1)
        speed, acc = float(np.sqrt(v2)), float(np.sqrt(a2))
        cmax = float(self.mat.sound_speed[present].max()) if present.size else 0.0
        dt, self.last_limit = time_step(
            h_force=self.cfg.h_force,
            h_heat=self.cfg.h_heat,
            sound_speed_max=cmax,
            speed_max=speed,
            accel_max=acc,
            nu_max=float(nu.max()) if nu.size else 0.0,
            alpha_max=float(alpha.max()) if alpha.size else 0.0,
            limits=self.cfg.limits,
            dynamics=self.cfg.dynamics and bool(any_mobile),
            dim=self.cfg.dim,
        )
        return dt

    # ------------------------------------------------------------------ step

    def _threads(self) -> int:
        if self.state.n < self.cfg.parallel_min_particles:
            return 1
        return int(self.cfg.threads or numba.config.NUMBA_NUM_THREADS)

    def step(self) -> float:
        """Advance one time step; returns the step (s)."""
        before = numba.get_num_threads()
        numba.set_num_threads(self._threads())
        try:
            return self._step()
        finally:
            numba.set_num_threads(before)

    def _step(self) -> float:
        s, cfg = self.state, self.cfg
        self._check_finite()
        self._neighbours()
        self._density()
        self._check_density()
        if cfg.sleeping and (self.accel_valid or not cfg.dynamics):
            g = float(np.linalg.norm(self._gravity)) or 1.0
            self.asleep, self.thermal_equilibrium = sleeping_mask(
                s.v,
                self.accel,
                s.temperature,
                s.phase,
                s.fixed_temperature,
                self.nb.start,
                self.nb.index,
                cfg.sleep_speed_eps * np.sqrt(g * cfg.h_force),
                cfg.sleep_temp_eps,
                cfg.sleep_accel_eps * g,
                s.body,
            )
        if cfg.heat:
            heat_rate(
                s.x,
                self._box,
                self.nb.start,
                self.nb.index,
                s.mass,
                s.rho,
                s.temperature,
                s.phase,
                s.e,
                self.mat.conductivity,
                self.mat.heat_capacity,
                self.mat.latent_heat,
                cfg.h_heat,
                self._sig_h,
                s.fixed_temperature,
                self.thermal_equilibrium,
                HEAT_MODELS.index(cfg.heat_model),
                self.heat_rate,
            )
        mob = self.mobile()
        if cfg.dynamics:
            accelerations(
                s.x,
                s.v,
                self._box,
                self.nb.start,
                self.nb.index,
                s.mass,
                s.phase,
                s.body,
                s.rho,
                s.p,
                self._rd,
                s.boundary_volume,
                self.mat.viscosity,
                self._c,
                s.temperature,
                cfg.h_force,
                self._sig_f,
                self._gravity,
                cfg.artificial_viscosity,
                cfg.contact_damping,
                cfg.wall_viscosity,
                self.mat.buoyancy_sigma,
                self.mat.t_max,
                mob,
                self.asleep,
                self.accel,
            )
            self.accel_valid = True
        dt = self.time_step()
        self.dt = dt
        if cfg.dynamics:
            self._check_speed(dt, mob)
            fluid = mob & (s.body < 0) if cfg.rigid else mob
            _kick_drift(s.x, s.v, self.accel, dt, fluid, self.asleep, cfg.sleeping)
            if cfg.rigid and self.body_state.shape[0]:
                step_bodies(
                    s.x, s.v, self.accel, s.mass, s.body, self.body_state, dt, cfg.spacing, cfg.dim
                )
            for k in range(3):
                if self._box[k] > 0:
                    s.x[:, k] = self._box_origin[k] + np.mod(
                        s.x[:, k] - self._box_origin[k], self._box[k]
                    )
        if cfg.heat:
            s.e += dt * self.heat_rate
        if cfg.dryers or cfg.ambient is not None:
            apply_sources(
                s.x,
                s.v,
                s.e,
                s.phase,
                self.mat.heat_capacity,
                self.mat.latent_heat,
                cfg.dryers,
                cfg.ambient,
                np.asarray(cfg.domain_lo),
                np.asarray(cfg.domain_hi),
                cfg.axes,
                dt,
            )
        update_phases(s.e, s.phase, s.body, self.mat.latent_heat)
        self._update_temperature()
        self.time += dt
        self.step_count += 1
        self._check_finite()
        return dt

    # ------------------------------------------------------------------ diagnostics

    def heat_energy(self) -> float:
        """Total enthalpy sum m e of non-wall particles, J (ice at 0 degC = 0)."""
        s = self.state
        m = s.phase != SOLID
        return float(np.sum(s.mass[m] * s.e[m]))

    def kinetic_energy(self) -> float:
        """Total kinetic energy, J."""
        s = self.state
        return float(0.5 * np.sum(s.mass * (s.v**2).sum(axis=1)))

    def refresh(self) -> None:
        """Recompute neighbours, density and pressure for the current positions (for output)."""
        before = numba.get_num_threads()
        numba.set_num_threads(self._threads())
        try:
            self._refresh()
        finally:
            numba.set_num_threads(before)

    def _refresh(self) -> None:
        self._update_temperature()
        self._neighbours()
        self._density()

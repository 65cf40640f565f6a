"""External heat sources (hair dryer) and ambient exchange near the tank walls (paper Sec. 7).

A hair dryer is a directional emitter: air particles inside its cone (apex
``position``, axis ``direction``, half-angle, ``range``) relax their
temperature towards the emitter temperature and their velocity towards
``speed * direction``, at ``rate`` (1/s). Near the walls of the tank (within
``width`` of the domain box) air and water particles relax towards the
ambient temperature at ``rate``, which dissipates the heat a source keeps
adding so the tank does not warm up without bound (the paper exchanges the
temperature outright; ``rate = inf`` does that).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .state import AIR, WATER


@dataclass(frozen=True)
class HairDryer:
    """A directional heat emitter (positions m, angles rad, degC, m/s, 1/s)."""

    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    half_angle_rad: float = 0.35
    range_m: float = 0.1
    temperature: float = 60.0
    speed: float = 1.0
    rate: float = 50.0

    def mask(self, x: np.ndarray) -> np.ndarray:
        """Which of the positions ``x`` (n, 3) lie inside the cone."""
        d = np.asarray(self.direction, np.float64)
        d = d / max(np.linalg.norm(d), 1e-300)
        rel = x - np.asarray(self.position, np.float64)
        along = rel @ d
        dist = np.linalg.norm(rel, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cosang = np.where(dist > 0, along / np.maximum(dist, 1e-300), 1.0)
        return (along >= 0) & (along <= self.range_m) & (cosang >= np.cos(self.half_angle_rad))


@dataclass(frozen=True)
class Ambient:
    """Temperature exchange with the ambient near the domain walls."""

    temperature: float = 20.0
    width_m: float = 0.0
    rate: float = 10.0


def _relax(value: np.ndarray, target: np.ndarray | float, rate: float, dt: float) -> np.ndarray:
    w = 1.0 if not np.isfinite(rate) else min(1.0, rate * dt)
    return value + w * (target - value)


def apply_sources(
    x: np.ndarray,
    v: np.ndarray,
    e: np.ndarray,
    phase: np.ndarray,
    heat_capacity: np.ndarray,
    latent_heat: float,
    dryers: list[HairDryer],
    ambient: Ambient | None,
    domain_lo: np.ndarray,
    domain_hi: np.ndarray,
    axes: list[int],
    dt: float,
) -> np.ndarray:
    """Apply emitters and ambient exchange for one step, in place; returns touched mask."""
    touched = np.zeros(len(x), bool)
    air = phase == AIR
    for s in dryers:
        m = s.mask(x) & air
        if not m.any():
            continue
        d = np.asarray(s.direction, np.float64)
        d = d / max(np.linalg.norm(d), 1e-300)
        e[m] = _relax(e[m], heat_capacity[AIR] * s.temperature, s.rate, dt)
        v[m] = _relax(v[m], s.speed * d, s.rate, dt)
        touched |= m
    if ambient is not None and ambient.width_m > 0:
        near = np.zeros(len(x), bool)
        for k in axes:
            near |= (x[:, k] - domain_lo[k] < ambient.width_m) | (
                domain_hi[k] - x[:, k] < ambient.width_m
            )
        for ph, target in (
            (AIR, heat_capacity[AIR] * ambient.temperature),
            (WATER, latent_heat + heat_capacity[WATER] * max(ambient.temperature, 0.0)),
        ):
            m = near & (phase == ph)
            if m.any():
                e[m] = _relax(e[m], target, ambient.rate, dt)
                touched |= m
    return touched

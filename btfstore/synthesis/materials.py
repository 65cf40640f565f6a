"""Procedural material maps for the BTF generator: height, albedo, roughness and specular colour.

Each class builds tileable (periodic) maps from a seeded
:class:`numpy.random.Generator`, so a material is reproducible from
``(class, size, seed, parameters)``. Heights are in texel units (one texel =
one unit of length), so slopes and shadow lengths do not depend on the
physical sample size.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Material classes the generator knows; ``carpet`` is an alias of ``fabric``.
MATERIAL_CLASSES = ("wood", "fabric", "stone", "leather", "metal")
_ALIASES = {"carpet": "fabric", "cloth": "fabric"}


@dataclass(frozen=True)
class Material:
    """Maps of a procedural material, shape (y, x) each.

    Attributes
    ----------
    name
        Material class.
    height
        (y, x) height field [texels], float64.
    albedo
        (y, x, 3) diffuse albedo, linear RGB in [0, 1].
    roughness
        (y, x) perceptual roughness in (0, 1]; GGX alpha = roughness**2.
    f0
        (y, x, 3) specular reflectance at normal incidence (Schlick), linear RGB.
    params
        The parameters and seed the maps were made from.
    """

    name: str
    height: np.ndarray
    albedo: np.ndarray
    roughness: np.ndarray
    f0: np.ndarray
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.height.shape[0]), int(self.height.shape[1]))


def fractal_noise(rng: np.random.Generator, shape: tuple[int, int], beta: float) -> np.ndarray:
    """Periodic 1/f**beta noise scaled to [0, 1], shape ``shape``.

    Examples
    --------
    >>> n = fractal_noise(np.random.default_rng(0), (16, 8), 2.0)
    >>> n.shape, float(n.min()), float(n.max())
    ((16, 8), 0.0, 1.0)
    """
    white = rng.standard_normal(shape)
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.rfftfreq(shape[1])[None, :]
    f = np.hypot(fy, fx)
    f[0, 0] = 1.0
    spectrum = np.fft.rfft2(white) * f ** (-beta / 2.0)
    spectrum[0, 0] = 0.0
    out = np.fft.irfft2(spectrum, s=shape)
    lo, hi = out.min(), out.max()
    return (out - lo) / (hi - lo) if hi > lo else np.zeros(shape)


def _mix(a: Any, b: Any, t: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return a + (b - a) * t[..., None]


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _wood(rng: np.random.Generator, ny: int, nx: int, p: dict[str, Any]) -> tuple:
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    warp = fractal_noise(rng, (ny, nx), 3.0)
    rings = p.get("rings", 6)
    u = (x / nx) * rings + p.get("warp", 1.5) * warp
    phase = u - np.floor(u)
    late = _smoothstep((phase - 0.55) / 0.35)  # dark latewood band
    fine = fractal_noise(rng, (ny, nx), 1.0)
    albedo = _mix((0.62, 0.40, 0.22), (0.30, 0.16, 0.07), np.clip(late + 0.15 * fine, 0, 1))
    height = p.get("pore_depth", 0.6) * (late - 0.5 * fine)
    roughness = 0.30 + 0.25 * late
    f0 = np.full((ny, nx, 3), 0.04)
    return height, albedo, roughness, f0


def _fabric(rng: np.random.Generator, ny: int, nx: int, p: dict[str, Any]) -> tuple:
    period = float(p.get("thread_period", 8))
    amp = p.get("amplitude", 3.0)
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    fx = (x % period) / period * 2 - 1
    fy = (y % period) / period * 2 - 1
    warp_profile = np.sqrt(np.clip(1 - fx**2, 0, 1))  # threads running along y
    weft_profile = np.sqrt(np.clip(1 - fy**2, 0, 1))  # threads running along x
    warp_on_top = ((np.floor(x / period) + np.floor(y / period)) % 2) == 0
    fuzz = fractal_noise(rng, (ny, nx), 0.5)
    height = amp * np.where(
        warp_on_top, 0.5 + 0.5 * warp_profile, 0.5 + 0.5 * weft_profile
    ) + 0.4 * amp * (fuzz - 0.5)
    c1 = np.array(p.get("warp_color", (0.55, 0.12, 0.10)))
    c2 = np.array(p.get("weft_color", (0.75, 0.62, 0.35)))
    albedo = np.where(warp_on_top[..., None], c1, c2) * (0.8 + 0.4 * fuzz[..., None])
    roughness = 0.75 + 0.2 * fuzz
    f0 = np.full((ny, nx, 3), 0.03)
    return height, np.clip(albedo, 0, 0.95), roughness, f0


def _stone(rng: np.random.Generator, ny: int, nx: int, p: dict[str, Any]) -> tuple:
    base = fractal_noise(rng, (ny, nx), 2.6)
    grain = fractal_noise(rng, (ny, nx), 0.8)
    height = p.get("amplitude", 4.0) * base + 0.5 * grain
    speck = (grain > 0.75).astype(np.float64)
    albedo = _mix((0.45, 0.44, 0.42), (0.20, 0.19, 0.18), 0.6 * base + 0.4 * speck)
    albedo += 0.25 * (grain < 0.2)[..., None]
    roughness = 0.55 + 0.3 * grain
    f0 = np.full((ny, nx, 3), 0.04)
    return height, np.clip(albedo, 0, 0.9), roughness, f0


def _leather(rng: np.random.Generator, ny: int, nx: int, p: dict[str, Any]) -> tuple:
    cell = float(p.get("cell_size", 10))
    n_pts = max(4, int(ny * nx / cell**2))
    pts = rng.uniform(0, 1, (n_pts, 2)) * (ny, nx)
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    dy = np.abs(y[..., None] - pts[:, 0])
    dx = np.abs(x[..., None] - pts[:, 1])
    dy = np.minimum(dy, ny - dy)
    dx = np.minimum(dx, nx - dx)
    d = np.sort(np.hypot(dy, dx), axis=-1)
    edge = d[..., 1] - d[..., 0]  # 0 on cell borders
    groove = np.exp(-((edge / p.get("groove_width", 1.5)) ** 2))
    fine = fractal_noise(rng, (ny, nx), 1.5)
    height = p.get("amplitude", 1.5) * (1 - groove) + 0.3 * fine
    albedo = _mix((0.36, 0.20, 0.11), (0.16, 0.08, 0.04), np.clip(groove + 0.3 * fine, 0, 1))
    roughness = 0.35 + 0.3 * groove
    f0 = np.full((ny, nx, 3), 0.045)
    return height, albedo, roughness, f0


_METAL_F0 = {
    "steel": (0.56, 0.57, 0.58),
    "gold": (1.00, 0.71, 0.29),
    "copper": (0.95, 0.64, 0.54),
    "aluminium": (0.91, 0.92, 0.92),
}


def _metal(rng: np.random.Generator, ny: int, nx: int, p: dict[str, Any]) -> tuple:
    kind = p.get("metal", "steel")
    if kind not in _METAL_F0:
        raise ValueError(f"unknown metal {kind!r}; choose from {', '.join(_METAL_F0)}")
    dents = fractal_noise(rng, (ny, nx), 3.2)
    scratch = fractal_noise(rng, (ny, nx), 0.3)
    height = p.get("amplitude", 1.2) * dents
    roughness = p.get("roughness", 0.18) + 0.12 * scratch
    f0 = np.broadcast_to(np.array(_METAL_F0[kind]), (ny, nx, 3)) * (0.9 + 0.1 * dents[..., None])
    albedo = np.full((ny, nx, 3), 0.02)
    return height, albedo, np.clip(roughness, 0.05, 1), np.array(f0)


_BUILDERS: dict[str, Callable[..., tuple]] = {
    "wood": _wood,
    "fabric": _fabric,
    "stone": _stone,
    "leather": _leather,
    "metal": _metal,
}


def make_material(
    kind: str, size: tuple[int, int] | int = 128, *, seed: int = 0, **params: Any
) -> Material:
    """Build the maps of a procedural material.

    Parameters
    ----------
    kind
        One of :data:`MATERIAL_CLASSES` (or ``carpet``/``cloth`` for ``fabric``).
    size
        (y, x) texels, or one number for a square.
    seed
        Seed of the :class:`numpy.random.Generator` that draws the noise.
    **params
        Class parameters, e.g. ``amplitude`` (height scale [texels]) for
        stone, fabric, leather and metal; ``rings`` for wood;
        ``metal`` (steel, gold, copper, aluminium) and ``roughness`` for metal.

    Examples
    --------
    >>> m = make_material("stone", 32, seed=1)
    >>> m.height.shape, m.albedo.shape
    ((32, 32), (32, 32, 3))
    """
    name = _ALIASES.get(kind, kind)
    if name not in _BUILDERS:
        raise ValueError(
            f"unknown material class {kind!r}; choose from {', '.join(MATERIAL_CLASSES)}"
        )
    ny, nx = (size, size) if isinstance(size, int | np.integer) else (int(size[0]), int(size[1]))
    if ny < 2 or nx < 2:
        raise ValueError(f"material size must be at least 2 x 2 texels, got {ny} x {nx}")
    rng = np.random.default_rng(seed)
    height, albedo, roughness, f0 = _BUILDERS[name](rng, ny, nx, params)
    return Material(
        name=name,
        height=np.ascontiguousarray(height, dtype=np.float64),
        albedo=np.ascontiguousarray(np.clip(albedo, 0.0, 1.0), dtype=np.float64),
        roughness=np.ascontiguousarray(np.clip(roughness, 0.05, 1.0), dtype=np.float64),
        f0=np.ascontiguousarray(np.clip(f0, 0.0, 1.0), dtype=np.float64),
        params={"class": name, "seed": int(seed), "size": [ny, nx], **params},
    )

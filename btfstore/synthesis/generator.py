"""A physically plausible BTF generator: procedural height fields rendered with a microfacet BRDF.

Every texel of a :class:`~btfstore.synthesis.materials.Material` carries a GGX
microfacet BRDF (Trowbridge-Reitz distribution, separable Smith masking,
Schlick Fresnel) plus a Lambertian term. What makes the result a BTF and
not an SVBRDF is the height field:

- *shadowing*: a texel is lit only where the ray towards the light clears the
  height field (a soft-edged ray march, periodic boundary);
- *masking and parallax*: the camera ray through a texel of the rectified
  reference plane (the mean height) hits the height field somewhere else,
  and that point's material is what the texel shows;
- the local normal comes from the height field's slope.

The stored value is the apparent BRDF times the cosine at the local normal,
``f_r(l, v) * max(n . l, 0) * visibility(l)``, i.e. the ratio of the
reflected radiance to the irradiance a light at normal incidence would give
(the "cosine included" convention of the Bonn data). It is HDR: specular
highlights reach tens on metals and are never clamped.

Texel ``(y, x)`` sits at position ``(x, y)`` of a frame whose z axis is the
surface normal; azimuth ``phi`` turns from +x towards +y.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from cgstore.btfstore.sampling import Sampling, dome1
from cgstore.formats.color_models import LINEAR_RGB_NAMES

from .materials import Material, make_material

if TYPE_CHECKING:
    import xarray as xr

#: Soft shadow edge [texels of height]: visibility ramps from 0 to 1 over this clearance.
SHADOW_SOFTNESS = 0.5
#: Ray-march step along the surface [texels].
MARCH_STEP = 0.5


@numba.njit(cache=True, inline="always")
def _height_at(h: np.ndarray, yf: float, xf: float) -> float:
    ny, nx = h.shape
    y0 = math.floor(yf)
    x0 = math.floor(xf)
    fy = yf - y0
    fx = xf - x0
    ya = int(y0) % ny
    xa = int(x0) % nx
    yb = (ya + 1) % ny
    xb = (xa + 1) % nx
    top = h[ya, xa] * (1 - fx) + h[ya, xb] * fx
    bottom = h[yb, xa] * (1 - fx) + h[yb, xb] * fx
    return top * (1 - fy) + bottom * fy


@numba.njit(cache=True, parallel=True)
def light_visibility(
    h: np.ndarray, theta: np.ndarray, phi: np.ndarray, softness: float, step: float
) -> np.ndarray:
    """Soft shadow maps, (direction, y, x) float32 in [0, 1], for directions (theta, phi) [rad]."""
    ny, nx = h.shape
    nd = theta.shape[0]
    hmax = h.max()
    out = np.ones((nd, ny, nx), dtype=np.float32)
    max_steps = int(4 * max(ny, nx) / step) + 1
    for k in numba.prange(nd * ny):
        d = k // ny
        y = k % ny
        st = math.sin(theta[d])
        if st < 1e-6:
            continue
        dz = step * math.cos(theta[d]) / st
        dx = step * math.cos(phi[d])
        dy = step * math.sin(phi[d])
        for x in range(nx):
            z0 = h[y, x]
            n_steps = min(max_steps, int((hmax - z0) / max(dz, 1e-9)) + 2)
            vis = 1.0
            for s in range(1, n_steps + 1):
                clearance = z0 + s * dz - _height_at(h, y + s * dy, x + s * dx)
                v = 0.5 + clearance / softness
                if v < vis:
                    vis = max(v, 0.0)
                    if vis == 0.0:
                        break
            out[d, y, x] = vis
    return out


@numba.njit(cache=True, parallel=True)
def view_hits(h: np.ndarray, theta: np.ndarray, phi: np.ndarray, step: float) -> np.ndarray:
    """Texel (flat index y * nx + x) each camera ray hits, (direction, y, x) int32.

    The ray of texel (y, x) passes through that texel on the reference plane
    at the mean height and comes from direction (theta, phi) [rad].
    """
    ny, nx = h.shape
    nd = theta.shape[0]
    z_ref = h.mean()
    hmax = h.max() + 1e-9
    hmin = h.min() - 1e-9
    out = np.empty((nd, ny, nx), dtype=np.int32)
    for k in numba.prange(nd * ny):
        d = k // ny
        y = k % ny
        st = math.sin(theta[d])
        ct = math.cos(theta[d])
        if st < 1e-6 or ct < 1e-6:
            for x in range(nx):
                out[d, y, x] = y * nx + x
            continue
        tan_t = st / ct
        cp = math.cos(phi[d])
        sp = math.sin(phi[d])
        s_top = (hmax - z_ref) * tan_t
        s_bot = (hmin - z_ref) * tan_t
        n_steps = int((s_top - s_bot) / step) + 2
        for x in range(nx):
            s_prev = s_top
            f_prev = z_ref + s_top / tan_t - _height_at(h, y + s_top * sp, x + s_top * cp)
            s_hit = s_bot
            for i in range(1, n_steps + 1):
                s = max(s_top - i * step, s_bot)
                f = z_ref + s / tan_t - _height_at(h, y + s * sp, x + s * cp)
                if f <= 0.0:
                    denom = f_prev - f
                    s_hit = s_prev - f_prev * (s_prev - s) / denom if denom > 0 else s
                    break
                s_prev = s
                f_prev = f
            yi = int(math.floor(y + s_hit * sp + 0.5)) % ny
            xi = int(math.floor(x + s_hit * cp + 0.5)) % nx
            out[d, y, x] = yi * nx + xi
    return out


@numba.njit(cache=True, inline="always")
def _smith_g1(n_dot: float, a2: float) -> float:
    return 2.0 * n_dot / (n_dot + math.sqrt(a2 + (1.0 - a2) * n_dot * n_dot))


@numba.njit(cache=True, parallel=True)
def shade_tile(
    light_dirs: np.ndarray,
    light_rows: np.ndarray,
    view_dirs: np.ndarray,
    view_rows: np.ndarray,
    visibility: np.ndarray,
    hits: np.ndarray,
    normals: np.ndarray,
    albedo: np.ndarray,
    a2: np.ndarray,
    f0: np.ndarray,
    y0: int,
    y1: int,
    x0: int,
    x1: int,
) -> np.ndarray:
    """Apparent BRDF x cosine, (light, view, 3, y1 - y0, x1 - x0) float32.

    ``light_dirs``/``view_dirs`` are unit vectors (n, 3); ``light_rows`` and
    ``view_rows`` index ``visibility`` and ``hits`` (direction, y, x);
    ``normals``, ``albedo``, ``f0`` are (texel, 3), ``a2`` (texel,) = alpha**2.
    """
    nl = light_dirs.shape[0]
    nv = view_dirs.shape[0]
    ty = y1 - y0
    tx = x1 - x0
    out = np.zeros((nl, nv, 3, ty, tx), dtype=np.float32)
    inv_pi = 1.0 / math.pi
    for pair in numba.prange(nl * nv):
        li = pair // nv
        vi = pair % nv
        lx, ly, lz = light_dirs[li, 0], light_dirs[li, 1], light_dirs[li, 2]
        vx, vy, vz = view_dirs[vi, 0], view_dirs[vi, 1], view_dirs[vi, 2]
        hx, hy, hz = lx + vx, ly + vy, lz + vz
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        if hn < 1e-12:
            continue
        hx /= hn
        hy /= hn
        hz /= hn
        v_dot_h = max(vx * hx + vy * hy + vz * hz, 0.0)
        fresnel_w = (1.0 - v_dot_h) ** 5
        lrow = light_rows[li]
        vrow = view_rows[vi]
        for yy in range(ty):
            for xx in range(tx):
                t = hits[vrow, y0 + yy, x0 + xx]
                vis = visibility[lrow, t // hits.shape[2], t % hits.shape[2]]
                if vis <= 0.0:
                    continue
                nx_, ny_, nz_ = normals[t, 0], normals[t, 1], normals[t, 2]
                n_l = nx_ * lx + ny_ * ly + nz_ * lz
                n_v = nx_ * vx + ny_ * vy + nz_ * vz
                if n_l <= 0.0 or n_v <= 0.0:
                    continue
                n_h = max(nx_ * hx + ny_ * hy + nz_ * hz, 0.0)
                a = a2[t]
                q = n_h * n_h * (a - 1.0) + 1.0
                dist = a * inv_pi / (q * q)
                geom = _smith_g1(n_l, a) * _smith_g1(n_v, a)
                spec = dist * geom / (4.0 * n_l * n_v)
                scale = n_l * vis
                for c in range(3):
                    fc = f0[t, c] + (1.0 - f0[t, c]) * fresnel_w
                    diffuse = albedo[t, c] * inv_pi * (1.0 - f0[t, c])
                    out[li, vi, c, yy, xx] = (diffuse + spec * fc) * scale
    return out


def surface_normals(height: np.ndarray) -> np.ndarray:
    """Unit normals (y, x, 3) of a periodic height field [texels] by central differences."""
    dhdx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) / 2.0
    dhdy = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) / 2.0
    n = np.stack([-dhdx, -dhdy, np.ones_like(height)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


class BTFRenderer:
    """Renders any part of a material's BTF; also an array-like for :func:`dask.array.from_array`.

    Shadow and hit maps for every direction are computed once (small:
    directions x texels); each ``[light, view, channel, y, x]`` request then
    shades only what it asks for. Picklable, so Dask workers can render.

    Parameters
    ----------
    material
        The maps to render.
    lights, views
        Direction samplings (default: Dome I for both).
    shadows
        Trace shadows, masking and parallax from the height field. With
        ``False`` the result is the SVBRDF x cosine of the local normals.
    """

    def __init__(
        self,
        material: Material,
        lights: Sampling | None = None,
        views: Sampling | None = None,
        *,
        shadows: bool = True,
    ) -> None:
        self.material = material
        self.lights = lights or dome1()
        self.views = views or dome1()
        h = material.height
        ny, nx = material.shape
        self._light_vectors = self.lights.vectors()
        self._view_vectors = self.views.vectors()
        if shadows:
            self._vis = light_visibility(
                h, self.lights.theta, self.lights.phi, SHADOW_SOFTNESS, MARCH_STEP
            )
            self._hits = view_hits(h, self.views.theta, self.views.phi, MARCH_STEP)
        else:
            self._vis = np.ones((len(self.lights), ny, nx), np.float32)
            own = np.arange(ny * nx, dtype=np.int32).reshape(ny, nx)
            self._hits = np.ascontiguousarray(np.broadcast_to(own, (len(self.views), ny, nx)))
        self._normals = surface_normals(h).reshape(-1, 3)
        self._albedo = material.albedo.reshape(-1, 3)
        self._a2 = (material.roughness**4).reshape(-1)
        self._f0 = material.f0.reshape(-1, 3)
        self.shape = (len(self.lights), len(self.views), 3, ny, nx)
        self.dtype = np.dtype(np.float32)
        self.ndim = 5

    def render(
        self,
        light_index: Any = slice(None),
        view_index: Any = slice(None),
        y: slice = slice(None),
        x: slice = slice(None),
    ) -> np.ndarray:
        """Reflectance (light, view, 3, y, x) float32 of the chosen directions and texel ranges."""
        li = np.arange(self.shape[0])[light_index]
        vi = np.arange(self.shape[1])[view_index]
        li, vi = np.atleast_1d(li).astype(np.int64), np.atleast_1d(vi).astype(np.int64)
        y0, y1, _ = y.indices(self.shape[3])
        x0, x1, _ = x.indices(self.shape[4])
        return shade_tile(
            np.ascontiguousarray(self._light_vectors[li]),
            li,
            np.ascontiguousarray(self._view_vectors[vi]),
            vi,
            self._vis,
            self._hits,
            self._normals,
            self._albedo,
            self._a2,
            self._f0,
            y0,
            max(y0, y1),
            x0,
            max(x0, x1),
        )

    def __getitem__(self, key: Any) -> np.ndarray:
        if not isinstance(key, tuple):
            key = (key,)
        key = key + (slice(None),) * (5 - len(key))
        light, view, channel, y, x = key
        squeeze = [i for i, k in enumerate((light, view)) if isinstance(k, int | np.integer)]
        ys = y if isinstance(y, slice) else slice(int(y), int(y) + 1)
        xs = x if isinstance(x, slice) else slice(int(x), int(x) + 1)
        step_y, step_x = ys.step or 1, xs.step or 1
        block = self.render(light, view, slice(ys.start, ys.stop), slice(xs.start, xs.stop))
        block = block[:, :, channel, ::step_y, ::step_x]
        if not isinstance(y, slice):
            block = block[..., 0, :] if block.ndim == 5 else block[:, :, 0, :]
        if not isinstance(x, slice):
            block = block[..., 0]
        return block.squeeze(axis=tuple(squeeze)) if squeeze else block


def column_chunks(n_light: int, n_view: int, *, texels: int = 16) -> dict[str, int]:
    """Storage chunks for column-block access: every direction x ``texels`` texels of one row."""
    return {"light": n_light, "view": n_view, "y": 1, "x": texels}


def generated_btf(
    material: Material | str,
    lights: Sampling | None = None,
    views: Sampling | None = None,
    *,
    size: int | tuple[int, int] = 128,
    seed: int = 0,
    rows_per_block: int = 4,
    shadows: bool = True,
    **params: Any,
) -> xr.Dataset:
    """A ``btf`` dataset whose reflectance is rendered lazily, block by block (a dask array).

    Parameters
    ----------
    material
        A :class:`Material`, or a class name for :func:`make_material`
        (then ``size``, ``seed`` and ``**params`` are passed on).
    lights, views
        Samplings; default Dome I (151 x 151).
    rows_per_block
        Texel rows per dask block (every direction and all columns per block).
    shadows
        See :class:`BTFRenderer`.

    Returns
    -------
    xarray.Dataset
        Validated ``btf`` dataset, ``color_space="linear_rgb"``; writing it
        with :meth:`formats.store.StoreWriter.write_dataset` renders and
        writes one block at a time.

    Examples
    --------
    >>> from cgstore.btfstore.sampling import ubo2003
    >>> ds = generated_btf("wood", ubo2003(), ubo2003(), size=8)
    >>> dict(ds.sizes)
    {'light': 81, 'view': 81, 'channel': 3, 'y': 8, 'x': 8}
    """
    import json

    import dask.array as da
    from cgstore.formats.schemas import btf
    from dask.base import tokenize

    if isinstance(material, str):
        material = make_material(material, size, seed=seed, **params)
    renderer = BTFRenderer(material, lights, views, shadows=shadows)
    nl, nv, _, ny, nx = renderer.shape
    data = da.from_array(
        renderer,
        chunks=(nl, nv, 3, max(1, min(rows_per_block, ny)), nx),
        asarray=False,
        lock=False,
        meta=np.empty((0, 0, 0, 0, 0), np.float32),
        name="btf-generate-"
        + tokenize(
            material.height,
            material.albedo,
            material.roughness,
            material.f0,
            renderer.lights.theta,
            renderer.lights.phi,
            renderer.views.theta,
            renderer.views.phi,
            shadows,
        ),
    )
    return btf.from_numpy(
        data,
        renderer.lights.theta,
        renderer.lights.phi,
        renderer.views.theta,
        renderer.views.phi,
        channel=LINEAR_RGB_NAMES,
        color_space="linear_rgb",
        sampling=renderer.lights.name
        if renderer.lights.name == renderer.views.name
        else f"lights {renderer.lights.name}, views {renderer.views.name}",
        device="cgstore procedural generator (GGX + height-field shadowing)",
        reader="cgstore.btfstore.synthesis.generator",
        image_origin="top-left",
        generator_params=json.dumps(material.params, sort_keys=True),
    )


def write_generated(
    path: Any,
    group: str,
    material: Material | str,
    lights: Sampling | None = None,
    views: Sampling | None = None,
    *,
    size: int | tuple[int, int] = 128,
    seed: int = 0,
    overwrite: bool = False,
    compression: str = "gzip:1",
    chunk_texels: int = 16,
    progress: bool = False,
    **params: Any,
) -> None:
    """Render a material and stream it into a new store, chunked for column-block access.

    Examples
    --------
    >>> import tempfile, os
    >>> from cgstore.btfstore.sampling import ubo2003
    >>> p = os.path.join(tempfile.mkdtemp(), "g.h5")
    >>> write_generated(p, "btf/wood", "wood", ubo2003(), ubo2003(), size=4)
    """
    from cgstore.formats import store

    ds = generated_btf(material, lights, views, size=size, seed=seed, **params)
    nl, nv = ds.sizes["light"], ds.sizes["view"]
    chunks = column_chunks(nl, nv, texels=min(chunk_texels, ds.sizes["x"]))
    if_exists = "replace_group" if overwrite else "fail"
    store.write_dataset(
        path,
        group,
        ds,
        if_exists=if_exists,
        chunks=chunks,
        compression=compression,
        progress=progress,
    )

"""Small synthetic datasets of every kind, for the demo, the docs and the tests.

These are toys with the right structure and plausible values, not the
science: the BTF generator, the SPH solver, the gaze model and the retrieval
index replace each of them in their own packages.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import xarray as xr


def hemisphere_directions(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` near-uniform directions on the upper hemisphere (Fibonacci spiral), radians.

    Returns
    -------
    theta, phi
        Polar angle from the normal in [0, pi/2) and azimuth in [0, 2 pi), shape (n,).
    """
    i = np.arange(n) + 0.5
    cos_theta = 1.0 - i / n
    theta = np.arccos(cos_theta)
    phi = np.mod(i * np.pi * (3.0 - np.sqrt(5.0)), 2 * np.pi)
    return theta, phi


def _unit(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    return np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1
    )


def sample_btf(n_dirs: int = 13, size: int = 32, seed: int = 0) -> xr.Dataset:
    """A tiny ``btf``: textured Lambert + Blinn-Phong material, HDR highlights above 1."""
    from .schemas import btf

    rng = np.random.default_rng(seed)
    theta, phi = hemisphere_directions(n_dirs)
    w = _unit(theta, phi)
    yy, xx = np.mgrid[0:size, 0:size] / size
    stripes = 0.5 + 0.5 * np.sin(2 * np.pi * (3 * xx + 0.3 * rng.normal(size=(size, size))))
    albedo = np.stack([0.25 + 0.35 * stripes, 0.18 + 0.2 * stripes, 0.1 + 0.1 * stripes])
    gloss = 20.0 + 60.0 * (1 - stripes)
    h = w[:, None, :] + w[None, :, :]
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    n_dot_h = np.clip(h[..., 2], 0, 1)[..., None, None]
    cos_l = np.clip(w[:, 2], 0, 1)[:, None, None, None, None]
    spec = (gloss + 2) / (2 * np.pi) * n_dot_h**gloss
    refl = cos_l * (albedo[None, None] / np.pi + 0.04 * spec[:, :, None])
    return btf.from_numpy(
        refl.astype(np.float32),
        theta,
        phi,
        theta,
        phi,
        sampling=f"fibonacci ({n_dirs})",
        device="synthetic",
        image_origin="top-left",
        reader="cgstore.formats.samples",
    )


def sample_btf_factors(ds_btf: Any, rank: int = 8) -> xr.Dataset:
    """Per-channel (DFMF-layout) truncated SVD of a ``btf`` dataset."""
    from .schemas import btf_factors

    refl = np.asarray(ds_btf.reflectance.values, dtype=np.float64)
    n_l, n_v, n_c, ny, nx = refl.shape
    us, ss, vs = [], [], []
    for c in range(n_c):
        b = refl[:, :, c].reshape(n_l * n_v, ny * nx)
        u, s, vt = np.linalg.svd(b, full_matrices=False)
        us.append(u[:, :rank])
        ss.append(s[:rank])
        vs.append(vt[:rank].reshape(rank, ny, nx))
    return btf_factors.from_numpy(
        np.stack(us).astype(np.float32),
        np.stack(ss),
        np.stack(vs).astype(np.float32),
        ds_btf.light_theta.values,
        ds_btf.light_phi.values,
        ds_btf.view_theta.values,
        ds_btf.view_phi.values,
        channel=[str(c) for c in ds_btf.channel.values],
        sampling=ds_btf.attrs["sampling"],
    )


def sample_btf_basis(ds_factors: Any) -> xr.Dataset:
    """A ``btf_basis`` made of the first group's left factors."""
    from .schemas import btf_basis

    return btf_basis.from_numpy(
        ds_factors.U.values[0],
        ds_factors.S.values[0],
        ["sample"],
        patch_size=1,
        color_space="linear_rgb",
        cluster="demo",
    )


def sample_particles(n_side: int = 8, n_frames: int = 6, seed: int = 0) -> xr.Dataset:
    """A falling, warming cube of ice particles (ballistic, no SPH)."""
    from .schemas import particles

    rng = np.random.default_rng(seed)
    spacing = 0.01
    g = np.stack(np.meshgrid(*(np.arange(n_side),) * 3, indexing="ij"), -1).reshape(-1, 3)
    x0 = g * spacing + np.array([0.0, 0.0, 0.2]) + rng.normal(0, 1e-4, size=g.shape)
    n = len(x0)
    t = np.linspace(0.0, 0.1, n_frames)
    grav = np.array([0.0, 0.0, -9.81])
    pos = x0[None] + 0.5 * grav * t[:, None, None] ** 2
    vel = np.broadcast_to(grav * t[:, None, None], pos.shape)
    temp = -5.0 + 2.0 * t[:, None] / t[-1] * np.ones((1, n))
    mass = np.full(n, 917.0 * spacing**3)
    return particles.from_numpy(
        t,
        pos,
        vel,
        temp,
        np.full((n_frames, n), 917.0),
        np.zeros((n_frames, n), np.int8),
        mass,
        np.full(n, 917.0),
        np.full(n, 0.0),
        np.zeros(n, np.int32),
        smoothing_radius_force_m=2 * spacing,
        smoothing_radius_heat_m=3 * spacing,
        time_step_s=1e-4,
        scene={"name": "falling ice cube (synthetic)", "n_side": n_side},
    )


def sample_gaze(duration_s: float = 4.0, seed: int = 0) -> xr.Dataset:
    """Head pitch (120 Hz) and eye pitch (60 Hz) with one Gaussian bump per step."""
    from .schemas import gaze

    rng = np.random.default_rng(seed)
    t_m = np.arange(0, duration_s, 1 / 120)
    t_e = np.arange(0, duration_s, 1 / 60)
    step = 0.55
    starts = np.arange(0, duration_s - step, step)

    def bumps(t: np.ndarray, amp: float, sigma: float) -> np.ndarray:
        mu = starts + step / 2
        return amp * np.exp(-((t[:, None] - mu[None]) ** 2) / (2 * sigma**2)).sum(1)

    head = np.deg2rad(5 + bumps(t_m, 6.0, 0.08)) + rng.normal(0, 2e-3, t_m.size)
    eye = np.deg2rad(2 + bumps(t_e, 9.0, 0.05)) + rng.normal(0, 3e-3, t_e.size)
    eye[100:106] = np.nan  # a blink: missing samples are NaN
    return gaze.from_numpy(
        {"mocap": t_m, "eye": t_e},
        {
            "head_pitch": head,
            "eye_pitch": eye,
            "cycle_start": starts,
            "cycle_end": starts + step,
            "obstacle_position": np.array([[0.0, 4.0, 0.0]]),
        },
        trial="synthetic walk",
        device="synthetic",
        reader="cgstore.formats.samples",
    )


def sample_descriptors(n_images: int = 24, seed: int = 0) -> xr.Dataset:
    """A ``descriptors`` index of random NHOG/GIST descriptors with labels and weights."""
    from .schemas import descriptors

    rng = np.random.default_rng(seed)
    labels = np.array(["dog", "horse", "house"])[np.arange(n_images) % 3]
    domains = np.array(["photo", "sketch"])[(np.arange(n_images) // 3) % 2]
    hog = rng.random((n_images, 23 * 23, 31)).astype(np.float32)
    return descriptors.from_numpy(
        labels,
        domains,
        [f"synthetic/{i:04d}.png" for i in range(n_images)],
        ["0" * 64] * n_images,
        parameters={"note": "random descriptors for the demo", "hog_cell_px": 8},
        image_size=200,
        nhog=hog - hog.mean(axis=(1, 2), keepdims=True),
        gist=rng.random((n_images, 64, 4, 8)).astype(np.float32),
        weights=rng.random((n_images, 16)).astype(np.float32),
    )


def sample_store_datasets(seed: int = 0) -> dict[str, Any]:
    """One dataset of every kind, keyed by the group it is demonstrated in."""
    b = sample_btf(seed=seed)
    f = sample_btf_factors(b)
    return {
        "btf/sample": b,
        "btf_factors/sample": f,
        "btf_basis/sample": sample_btf_basis(f),
        "particles/falling_cube": sample_particles(seed=seed),
        "gaze/synthetic_walk": sample_gaze(seed=seed),
        "descriptors/sample": sample_descriptors(seed=seed),
    }

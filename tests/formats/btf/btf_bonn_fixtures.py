"""Builders for Bonn BTF test files: datasets to write, and raw header bytes spelled out."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from cgstore.formats.color_models import get_color_model
from cgstore.formats.schemas import btf, btf_factors

SHARED = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"


def dome1_angles() -> tuple[np.ndarray, np.ndarray]:
    """The real Dome I table: (theta, phi) [rad] of its 151 directions."""
    raw = np.fromfile(SHARED / "btf" / "bonn_dome1_angles.bin", dtype="<f8")
    table = raw.reshape(151, 3).T  # column-major 3 x 151
    phi, elevation = table[0], table[1]
    return np.pi / 2 - elevation, phi


def factors_dataset(
    n_lights: int = 3,
    n_views: int = 4,
    height: int = 5,
    width: int = 6,
    ranks: tuple[int, ...] = (3, 2, 2),
    *,
    model: str = "yuv_log",
    seed: int = 0,
    cpg: int = 1,
    angles: tuple[np.ndarray, np.ndarray] | None = None,
    **attrs: object,
):
    """A ``btf_factors`` dataset with orthonormal-ish factors and HDR-scale S."""
    rng = np.random.default_rng(seed)
    groups = len(ranks)
    k = max(ranks)
    rows = n_lights * n_views * cpg
    U = np.zeros((groups, rows, k), np.float32)
    V = np.zeros((groups, k, height, width), np.float32)
    S = np.zeros((groups, k), np.float32)
    for g, r in enumerate(ranks):
        q, _ = np.linalg.qr(rng.normal(size=(rows, r)))
        U[g, :, :r] = q
        qv, _ = np.linalg.qr(rng.normal(size=(height * width, r)))
        V[g, :r] = qv.T.reshape(r, height, width)
        S[g, :r] = np.sort(rng.uniform(1, 300, r))[::-1]
    if angles is None:
        lt, lp = np.linspace(0, 1.3, n_lights), np.linspace(-3, 3, n_lights)
        vt, vp = np.linspace(0.1, 1.2, n_views), np.linspace(-2, 2, n_views)
    else:
        (lt, lp), (vt, vp) = angles, angles
    names = ("R", "G", "B")[: groups * cpg] if groups * cpg <= 3 else None
    channel = names or tuple(f"L{i}" for i in range(groups * cpg))
    cm = get_color_model(model)
    return btf_factors.from_numpy(
        U.astype(np.float16),
        S,
        V,
        lt.astype(np.float32),
        lp.astype(np.float32),
        vt.astype(np.float32),
        vp.astype(np.float32),
        channel=channel,
        rank=np.array(ranks),
        color_space=cm.color_space,
        color_model=cm.config(),
        sampling="test",
        **attrs,
    )


def btf_dataset(n_lights=2, n_views=3, height=5, width=4, seed=0, **attrs):
    """A small HDR ``btf`` dataset (values up to ~2000, exact in half precision)."""
    rng = np.random.default_rng(seed)
    refl = rng.uniform(0, 2000, (n_lights, n_views, 3, height, width)).astype(np.float16)
    return btf.from_numpy(
        refl,
        np.linspace(0, 1, n_lights).astype(np.float32),
        np.zeros(n_lights, np.float32),
        np.linspace(0, 1.2, n_views).astype(np.float32),
        np.linspace(-1, 1, n_views).astype(np.float32),
        sampling="test",
        **attrs,
    )


# ----------------------------------------------------------------- spelled-out bytes


def meta_v1() -> bytes:
    """Version-1 meta block: u32 size 264, u32 version 1, 3 x 80 chars, ppmm, RGB scale."""
    body = struct.pack("<I", 1)  # version
    body += b"dome".ljust(80, b"\0") + b"cam".ljust(80, b"\0") + b"led".ljust(80, b"\0")
    body += struct.pack("<f3f", 10.0, 1.0, 1.0, 1.0)
    assert len(body) + 4 == 264
    return struct.pack("<I", 264) + body


def meta_v4(names: list[str], xml: bytes = b"<m/>") -> bytes:
    """Version-4 meta block with cosine flag, XML and channel names."""
    body = struct.pack("<I", 4)
    body += b"\0" * 240 + struct.pack("<f3f", 0.0, 1.0, 1.0, 1.0)
    body += struct.pack("<I", 1)  # cosine flag
    body += struct.pack("<I", len(xml)) + xml
    body += struct.pack("<I", len(names))
    for n in names:
        body += struct.pack("<I", len(n)) + n.encode()
    return struct.pack("<I", len(body) + 4) + body


def sampling(views: list[tuple[float, float]], lights: list[tuple[float, float]]) -> bytes:
    """u32 nViews; per view 2 f32 (theta, phi), u32 nLights, nLights x 2 f32."""
    out = struct.pack("<I", len(views))
    for t, p in views:
        out += struct.pack("<2fI", t, p, len(lights))
        for lt, lp in lights:
            out += struct.pack("<2f", lt, lp)
    return out


def halfs(values) -> bytes:
    """Little-endian IEEE halfs."""
    return np.asarray(values, dtype="<f2").tobytes()


def svd_record(s, u, sv, scalar_size: int = 2) -> bytes:
    """u8 scalar size, u32 k, rows, cols, then S, U (rows x k), S*V (cols x k), row-major."""
    u = np.asarray(u, np.float64)
    sv = np.asarray(sv, np.float64)
    dtype = {2: "<f2", 4: "<f4", 8: "<f8"}[scalar_size]
    head = struct.pack("<BIII", scalar_size, u.shape[1], u.shape[0], sv.shape[0])
    return head + b"".join(np.asarray(a, dtype).tobytes() for a in (s, u, sv))


def write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path

"""Fill closed triangle meshes (anything meshio reads) with lattice particles.

A lattice point is inside when the generalised winding number of the mesh
around it is above 1/2 (sum of the signed solid angles of the triangles,
Van Oosterom & Strackee 1983, over 4 pi). This is robust to small holes and
needs no ray casting.
"""

from __future__ import annotations

import os

import numpy as np
from cgstore.formats.errors import FormatError
from numba import njit, prange


@njit(cache=True, parallel=True)
def winding_numbers(points, verts, tris):
    """Generalised winding number of the mesh (verts (m,3), tris (k,3)) at points (n,3)."""
    n = points.shape[0]
    out = np.zeros(n)
    for p in prange(n):
        acc = 0.0
        for t in range(tris.shape[0]):
            a = verts[tris[t, 0]] - points[p]
            b = verts[tris[t, 1]] - points[p]
            c = verts[tris[t, 2]] - points[p]
            la = np.sqrt(a @ a)
            lb = np.sqrt(b @ b)
            lc = np.sqrt(c @ c)
            det = (
                a[0] * (b[1] * c[2] - b[2] * c[1])
                - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0])
            )
            den = la * lb * lc + (a @ b) * lc + (b @ c) * la + (c @ a) * lb
            acc += 2.0 * np.arctan2(det, den)
        out[p] = acc / (4.0 * np.pi)
    return out


def read_triangles(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (m, 3) and triangles (k, 3) of a mesh file read by meshio."""
    import meshio

    try:
        mesh = meshio.read(path)
    except Exception as exc:  # meshio raises many types
        raise FormatError(f"{path}: meshio cannot read this mesh ({exc})") from None
    tris = [c.data for c in mesh.cells if c.type == "triangle"]
    quads = [c.data for c in mesh.cells if c.type == "quad"]
    for q in quads:
        tris.append(np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]))
    if not tris:
        raise FormatError(f"{path}: the mesh has no triangle or quad cells to voxelise")
    verts = np.asarray(mesh.points, np.float64)
    if verts.shape[1] == 2:
        verts = np.c_[verts, np.zeros(len(verts))]
    return verts, np.ascontiguousarray(np.concatenate(tris), dtype=np.int64)


def inside_mesh(points: np.ndarray, verts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Boolean mask of the ``points`` (n, 3) inside the closed mesh.

    Only points inside the mesh's bounding box are evaluated.
    """
    points = np.asarray(points, np.float64)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    box = np.all((points >= lo) & (points <= hi), axis=1)
    out = np.zeros(len(points), bool)
    if box.any():
        w = winding_numbers(np.ascontiguousarray(points[box]), verts, tris)
        out[box] = w > 0.5
    return out

"""Small stored BTF matrices for the btfstore tests (written with the real store)."""

from __future__ import annotations

import numpy as np
from cgstore.btfstore.factorize.matrix import BTFMatrix
from cgstore.formats import store
from cgstore.formats.schemas import btf


def store_matrix(path, B, shape, *, group="btf/m", dtype=np.float32, rows_per_block=1):
    """Store matrix ``B`` (rows = light x view x channel, columns = y x x) as a ``btf``."""
    nl, nv, nc, ny, nx = shape
    refl = np.asarray(B).reshape(nl, nv, nc, ny, nx).astype(dtype)
    lt = np.linspace(0.0, 1.2, nl)
    vt = np.linspace(0.0, 1.2, nv)
    ds = btf.from_numpy(
        refl, lt, np.zeros(nl), vt, np.zeros(nv), channel=[f"c{i}" for i in range(nc)]
    )
    with store.create(path, overwrite=True) as st:
        st.write_dataset(group, ds, chunks={"light": nl, "view": nv, "y": 1, "x": nx})
    stored = refl.reshape(nl * nv * nc, ny * nx).astype(np.float64)
    return BTFMatrix(path, group, rows_per_block=rows_per_block), stored


def decaying_matrix(n, m, *, decay=0.75, rank=None, seed=0):
    """Random n x m matrix with singular values ``decay**i``."""
    rng = np.random.default_rng(seed)
    r = rank or min(n, m)
    Q1, _ = np.linalg.qr(rng.standard_normal((n, r)))
    Q2, _ = np.linalg.qr(rng.standard_normal((m, r)))
    return (Q1 * decay ** np.arange(r)) @ Q2.T


def optimum(B, k):
    """Eckart-Young optimum of the relative Frobenius error at rank k."""
    s = np.linalg.svd(B, compute_uv=False)
    return float(np.sqrt(np.sum(s[k:] ** 2) / np.sum(s**2)))


def relative_error(B, U):
    return float(np.linalg.norm(B - U @ (U.T @ B)) / np.linalg.norm(B))

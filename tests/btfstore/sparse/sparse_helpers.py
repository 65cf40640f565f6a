"""Helpers of the sparse-reconstruction tests."""

from __future__ import annotations

import numpy as np


def orthonormal(n: int, k: int, seed: int = 0) -> np.ndarray:
    """A random (n, k) matrix with orthonormal columns."""
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((n, k)))
    return q

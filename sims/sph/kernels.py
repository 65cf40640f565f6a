"""SPH smoothing kernels (cubic spline, compact support ``h``) for 1-3 dimensions.

The support radius ``h`` is the radius inside which neighbours count (the
paper's ``h_F`` and ``h_H``). With ``q = r / h``::

    W(q) = sigma_d * (6 (q^3 - q^2) + 1)   for q <= 1/2
         = sigma_d * 2 (1 - q)^3           for 1/2 < q <= 1

with ``sigma_1 = 4 / (3 h)``, ``sigma_2 = 40 / (7 pi h^2)``, ``sigma_3 = 8 / (pi h^3)``
so that the kernel integrates to one. Laplacians (heat, viscosity) use the
Brookshaw/Morris approximation ``2 (r . grad W) / (r^2 + eta^2)``, which is
far less noisy than the second derivative of the spline.
"""

from __future__ import annotations

import math

from cgstore.formats.errors import ParameterError
from numba import njit

#: Regularisation of the Laplacian approximation: ``eta^2 = ETA2 * h^2``.
ETA2 = 0.01


def cubic_sigma(h: float, dim: int) -> float:
    """Normalisation ``sigma_d`` of the cubic spline with support ``h`` (m) in ``dim`` dims.

    Examples
    --------
    >>> round(cubic_sigma(1.0, 1), 6)
    1.333333
    """
    if dim == 1:
        return 4.0 / (3.0 * h)
    if dim == 2:
        return 40.0 / (7.0 * math.pi * h * h)
    if dim == 3:
        return 8.0 / (math.pi * h**3)
    raise ParameterError(f"dimension must be 1, 2 or 3, got {dim}")


@njit(cache=True, inline="always")
def w_cubic(r: float, h: float, sigma: float) -> float:
    """Kernel value W(r) (m^-dim); zero outside the support."""
    q = r / h
    if q <= 0.5:
        return sigma * (6.0 * (q * q * q - q * q) + 1.0)
    if q <= 1.0:
        t = 1.0 - q
        return sigma * 2.0 * t * t * t
    return 0.0


@njit(cache=True, inline="always")
def dw_cubic(r: float, h: float, sigma: float) -> float:
    """Radial derivative dW/dr (m^-dim-1); ``grad_i W = dW/dr * r_ij / r``."""
    q = r / h
    if q <= 0.5:
        return sigma * (18.0 * q * q - 12.0 * q) / h
    if q <= 1.0:
        t = 1.0 - q
        return -sigma * 6.0 * t * t / h
    return 0.0

"""Eigenvalues of a diagonal plus low-rank symmetric matrix by exact counting (numba kernels).

Algorithm 1 asks, for every proposed swap, for the extreme eigenvalues of
``G' = G + W^T D W``. In the eigenbasis of ``G = V diag(lam) V^T`` that is
``diag(lam) + Y T Y^T`` with ``Y = V^T W^T`` (k x m) and ``T = D = diag(+-1)``.
For any ``mu`` that is not one of the ``lam`` (Haynsworth inertia additivity on
``[[diag(lam) - mu, Y], [Y^T, -T]]``),

    n_+(G' - mu) = #{lam_i > mu} + n_+(C(mu)) - #{t_j < 0},
    C(mu) = -T - Y^T (diag(lam) - mu)^-1 Y        (m x m),

so the number of eigenvalues of ``G'`` above ``mu`` costs ``O(k m^2)`` — no
``O(k^3)`` eigensolver, no iteration that can stall. Bisection on that count
gives any eigenvalue to a requested relative accuracy. Poles close to ``mu``
are moved out of ``C(mu)`` into a small bordered matrix (see
:func:`count_above`), so clustered eigenvalues and components that should
deflate cost no accuracy: the eigenvalues come out with an absolute accuracy
of about ``eps * lam_max / NEAR``.

These are the kernels of :class:`btfstore.sparse.kappa_tracking.SpectralKappa`;
``tests/btfstore/sparse_acquisition/test_sparse_eigen_counts.py`` checks them
against ``numpy.linalg.eigvalsh``.
"""

from __future__ import annotations

import numba
import numpy as np

#: Poles closer to ``mu`` than this times ``max(lam_max, |mu|)`` are kept out of ``C(mu)``.
NEAR = 1e-3
#: At most this many near poles go into the bordered matrix (the nearest ones).
MAX_NEAR = 96


@numba.njit(cache=True)
def count_above(mu: float, lam: np.ndarray, Y: np.ndarray, t: np.ndarray) -> int:
    """Eigenvalues of ``diag(lam) + Y diag(t) Y^T`` greater than ``mu``.

    ``lam`` ascending (k,), ``Y`` (k, m), ``t`` (m,) of +1 / -1.

    Poles ``lam_i`` near ``mu`` would make ``C(mu)`` huge and its small
    eigenvalues mere rounding (clustered eigenvalues, components ``y_i ~ 0``
    that should deflate). They are kept out of the sum instead: with ``N`` the
    near and ``F`` the far poles, the Schur complement of the far block of
    ``[[diag(lam) - mu, Y], [Y^T, -T]]`` is the bordered matrix
    ``S = [[diag(lam_N) - mu, Y_N], [Y_N^T, -T - Y_F^T (diag(lam_F) - mu)^-1 Y_F]]``
    and ``n_+(G' - mu) = #{i in F: lam_i > mu} + n_+(S) - #{t_j < 0}``.
    """
    k = lam.size
    m = t.size
    n_neg_t = 0
    for a in range(m):
        if t[a] < 0:
            n_neg_t += 1
    # near poles: a contiguous window of the sorted lam around mu
    delta = NEAR * max(abs(lam[k - 1]), abs(mu))
    right = np.searchsorted(lam, mu, side="right")  # lam[:right] <= mu
    lo = right
    hi = right  # near = lam[lo:hi]
    while hi - lo < MAX_NEAR:
        take_lo = lo > 0 and mu - lam[lo - 1] <= delta
        take_hi = hi < k and lam[hi] - mu <= delta
        if take_lo and (not take_hi or mu - lam[lo - 1] <= lam[hi] - mu):
            lo -= 1
        elif take_hi:
            hi += 1
        else:
            break
    n_near = hi - lo
    size = n_near + m
    above = k - hi  # far poles above mu (all of lam[hi:] are > mu)
    if size == 0:
        return above
    S = np.zeros((size, size))
    for a in range(m):
        S[n_near + a, n_near + a] = -t[a]
    for i in range(k):
        if lo <= i < hi:
            continue
        d = lam[i] - mu
        if d == 0.0:  # only when more than MAX_NEAR poles sit on mu
            d = 2.220446049250313e-16 * max(abs(lam[k - 1]), 1e-300)
        inv = 1.0 / d
        for a in range(m):
            ya = Y[i, a] * inv
            for b in range(a, m):
                S[n_near + a, n_near + b] -= ya * Y[i, b]
    for j in range(n_near):
        i = lo + j
        S[j, j] = lam[i] - mu
        for a in range(m):
            S[j, n_near + a] = Y[i, a]
    for a in range(size):
        for b in range(a + 1, size):
            S[b, a] = S[a, b]
    w = np.linalg.eigvalsh(S)
    n_pos = 0
    for a in range(size):
        if w[a] > 0:
            n_pos += 1
    return above + n_pos - n_neg_t


@numba.njit(cache=True)
def eigenvalue_from_top(
    j: int,
    lam: np.ndarray,
    Y: np.ndarray,
    t: np.ndarray,
    lo: float,
    hi: float,
    rtol: float,
) -> float:
    """The ``j``-th largest eigenvalue (``j = 1``: the largest) of ``diag(lam) + Y diag(t) Y^T``.

    ``[lo, hi]`` must bracket it (``count_above(lo) >= j > count_above(hi)``);
    bisection (geometric while ``lo > 0``) until ``hi - lo <= rtol * hi``.
    """
    for _ in range(200):
        if hi - lo <= rtol * abs(hi):
            break
        mid = np.sqrt(lo * hi) if lo > 0.0 else 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi:
                break
        if count_above(mid, lam, Y, t) >= j:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@numba.njit(cache=True)
def extreme_eigenvalues(
    lam: np.ndarray, Y: np.ndarray, t: np.ndarray, rtol: float, kappa_bound: float = 0.0
) -> tuple[float, int, float, bool]:
    """``(lam_max, n_zero, lam_low, exact)`` of ``G' = diag(lam) + Y diag(t) Y^T`` (PSD).

    ``n_zero`` eigenvalues lie at or below ``lam_max * eps * 4k`` (numerically
    zero, as :func:`btfstore.sparse.kappa_tracking.gram_score` counts them) and
    ``lam_low`` is the smallest eigenvalue above that floor (``0`` if none).
    Brackets: Weyl's inequalities with ``||y_j||^2`` of the added (``t > 0``)
    and removed (``t < 0``) columns, and the diagonal of ``G'`` (Rayleigh
    quotients: ``lam_max >= max_i G'_ii``, ``lam_min <= min_i G'_ii``).

    With ``kappa_bound > 0`` the call may stop early once it has proved
    ``sqrt(lam_max / lam_min) > kappa_bound`` (Algorithm 1's reject): it then
    returns ``exact = False`` with a lower bound of ``lam_max`` and an upper
    bound of ``lam_min`` whose ratio exceeds ``kappa_bound^2``.
    """
    k = lam.size
    m = t.size
    plus = 0.0
    minus = 0.0
    for a in range(m):
        s = 0.0
        for i in range(k):
            s += Y[i, a] * Y[i, a]
        if t[a] > 0:
            plus += s
        else:
            minus += s
    d_max = -np.inf
    d_min = np.inf
    for i in range(k):
        d = lam[i]
        for a in range(m):
            d += t[a] * Y[i, a] * Y[i, a]
        d_max = max(d_max, d)
        d_min = min(d_min, d)
    if kappa_bound > 0.0 and d_min > 0.0:
        target = kappa_bound * kappa_bound
        if d_max > target * d_min * (1.0 + 1e-12):
            return d_max, 0, d_min, False
        # does G' have an eigenvalue below d_max / kappa_bound^2 (with margin)?
        mu = d_max / target * (1.0 - 1e-12)
        if count_above(mu, lam, Y, t) < k:
            return d_max, 0, mu, False
    lo = max(lam[k - 1] - minus, d_max, 0.0)
    hi = (lam[k - 1] + plus) * (1.0 + 1e-15) + 1e-300
    lam_max = eigenvalue_from_top(1, lam, Y, t, lo, hi, rtol)
    if lam_max <= 0.0:
        return 0.0, k, 0.0, True
    if kappa_bound > 0.0:  # lam_max is known: one count decides a reject
        mu = lam_max / (kappa_bound * kappa_bound) * (1.0 - 1e-12)
        if mu > lam_max * 2.220446049250313e-16 * k * 4 and count_above(mu, lam, Y, t) < k:
            return lam_max, 0, mu, False
    floor = lam_max * 2.220446049250313e-16 * k * 4
    above = count_above(floor, lam, Y, t)
    n_zero = k - above
    if above == 0:
        return lam_max, k, 0.0, True
    # the smallest eigenvalue above the floor is the `above`-th largest
    lo = floor
    hi = lam_max * (1.0 + 1e-15)
    if n_zero == 0:
        lo = max(floor, lam[0] - minus)
        hi = min(hi, d_min * (1.0 + 1e-15) + 1e-300, (lam[0] + plus) * (1.0 + 1e-15) + 1e-300)
    low = eigenvalue_from_top(above, lam, Y, t, lo, hi, rtol)
    return lam_max, n_zero, low, True

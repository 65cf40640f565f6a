"""Graph-Based Visual Saliency (Harel, Koch & Perona, NIPS 2007) in numpy/numba.

Defaults follow the authors' MATLAB release: colour (DKL opponent axes),
intensity and orientation (Gabor at 0/45/90/135 deg) channels computed at
pyramid levels 2-4 and resized to a master map whose larger side is 32;
activation by the equilibrium distribution of a Markov chain whose edge
weights are ``|M(i) - M(j)| F(i, j)`` (``sigma = 0.15`` x the mean map side),
normalisation ``A.^1.5`` (the release's default ``normalizationType = 1``,
``graphsalapply`` algtype 4; ``normalisation="graph"`` runs the paper's second
chain with weights ``A(j) F(i, j)``, sigma fraction 0.06, the release's type 2);
Gabor energies are attenuated over 13 px at each border and the master map
over 4 px (``attenuateBordersGBVS``, :func:`attenuate_borders`); channel maps
are the mean of their feature maps, the master map their sum, blurred
(sigma = 0.02 x the larger side), resized to the image and normalised to [0, 1].
One difference remains: the Gabor energy is ``sqrt(f0^2 + f90^2)`` where the
release sums ``|f0| + |f90|``.

Equilibrium distributions. Both chains are reversible, so their equilibria
have closed forms: with symmetric weights ``w_ij`` the stationary distribution
of the column-normalised chain is ``pi_j ~ sum_i w_ij`` (the degree); for the
normalisation chain ``P(j -> i) ~ A_i F_ij`` detailed balance gives
``pi_j ~ A_j sum_k A_k F_kj``. ``solver="exact"`` (default) uses them;
The exact path never forms the n x n matrix: the Gaussian falloff is separable
(``F = Gy (x) Gx``), so activation degrees are a numba double loop and ``F a``
is ``Gy A Gx`` (20x faster than the dense form).
``solver="power"`` runs the authors' power iteration, capped at ``max_iter``
steps and stopped at an L1 change ``< tol``; both give the same map (tested).

Robustness. Flat feature maps (the colour channels of an R=G=B sketch, every
channel of a constant image) have no edges; they contribute nothing instead of
the 0/0 (NaN) a naive column normalisation produces. A flat master map is
returned as ones. Images smaller than the pyramid needs keep their last
level (at least 2 px per side).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from cgstore.formats.errors import NumericalError
from numba import njit

from ..imageio import as_rgb_uint8
from ..weights import normalise_map

#: The parameters GBVS uses by default (stored with an index).
GBVS_DEFAULTS: dict[str, object] = {
    "max_map_side": 32,
    "levels": (2, 3, 4),
    "sigma_frac_act": 0.15,
    "sigma_frac_norm": 0.06,
    "gabor_angles_deg": (0.0, 45.0, 90.0, 135.0),
    "blur_frac": 0.02,
    "normalisation": "power",
    "border_orientation_px": 13,
    "border_master_px": 4,
}

#: Normalisations of an activation map: the release's type 1 (default) and type 2.
NORMALISATIONS = ("power", "graph")

# Opponent axes of DKL space as linear RGB combinations (luminance, L-M, S-(L+M)).
_DKL = np.array([[0.299, 0.587, 0.114], [0.5, -0.5, 0.0], [-0.25, -0.25, 0.5]])


@lru_cache(maxsize=16)
def _falloff(h: int, w: int, sigma: float) -> np.ndarray:
    """F(i, j) = exp(-d_ij^2 / (2 sigma^2)) between the pixels of an h x w lattice."""
    yy, xx = np.mgrid[0:h, 0:w]
    p = np.stack([yy.ravel(), xx.ravel()], axis=1).astype(np.float64)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    f = np.exp(-d2 / (2.0 * sigma**2))
    f.setflags(write=False)
    return f


def _gauss_1d(n: int, sigma: float) -> np.ndarray:
    """G[a, b] = exp(-(a - b)^2 / (2 sigma^2)) on a line of n nodes (F is its tensor product)."""
    d = np.arange(n, dtype=np.float64)
    return np.exp(-((d[:, None] - d[None, :]) ** 2) / (2.0 * sigma**2))


@njit(cache=True)
def _activation_degrees(m: np.ndarray, gy: np.ndarray, gx: np.ndarray) -> np.ndarray:
    """d_j = sum_i F_ij |m_i - m_j|, F_ij = gy[y_i, y_j] gx[x_i, x_j], without an n x n matrix."""
    h, w = m.shape
    out = np.zeros((h, w))
    for yj in range(h):
        for xj in range(w):
            mj = m[yj, xj]
            acc = 0.0
            for yi in range(h):
                gyv = gy[yi, yj]
                row = 0.0
                for xi in range(w):
                    row += gx[xi, xj] * abs(m[yi, xi] - mj)
                acc += gyv * row
            out[yj, xj] = acc
    return out


@njit(cache=True)
def power_iteration(markov: np.ndarray, max_iter: int, tol: float) -> tuple[np.ndarray, int]:
    """Equilibrium of a column-stochastic matrix by capped power iteration.

    Columns summing to zero lose their mass; the vector is renormalised to sum
    one every step. Returns the distribution (zeros when all mass vanished) and
    the number of iterations run.
    """
    n = markov.shape[0]
    v = np.full(n, 1.0 / n)
    nxt = np.empty(n)
    for it in range(1, max_iter + 1):
        total = 0.0
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += markov[i, j] * v[j]
            nxt[i] = s
            total += s
        if total <= 0.0:
            return np.zeros(n), it
        change = 0.0
        for i in range(n):
            x = nxt[i] / total
            change += abs(x - v[i])
            v[i] = x
        if change < tol:
            return v, it
    return v, max_iter


def _column_normalise(weights: np.ndarray) -> np.ndarray:
    s = weights.sum(axis=0)
    return np.divide(weights, s[None, :], out=np.zeros_like(weights), where=s[None, :] > 0)


def equilibrium(
    weights: np.ndarray | None,
    *,
    reversible_form: np.ndarray | None = None,
    solver: str = "exact",
    max_iter: int = 1000,
    tol: float = 1e-10,
) -> np.ndarray:
    """Equilibrium distribution of the chain with (unnormalised) column weights ``weights``.

    ``reversible_form`` is the closed-form (unnormalised) equilibrium used by
    ``solver="exact"`` (``weights`` may then be ``None``); ``solver="power"``
    iterates the column-normalised ``weights``.
    Returns zeros when the chain has no edges.
    """
    if solver == "exact":
        pi = np.asarray(reversible_form, dtype=np.float64)
        total = pi.sum()
        return pi / total if total > 0 else np.zeros_like(pi)
    if solver == "power":
        pi, _ = power_iteration(_column_normalise(weights), int(max_iter), float(tol))
        return pi
    raise ValueError(f"unknown solver {solver!r}; expected 'exact' or 'power'")


def activation(
    feature: np.ndarray, sigma_frac: float = 0.15, *, solver: str = "exact", **kw: object
) -> np.ndarray:
    """GBVS activation of an (h, w) feature map: equilibrium of ``|M_i - M_j| F_ij``."""
    h, w = feature.shape
    sigma = float(sigma_frac * (h + w) / 2.0)
    if solver == "exact":  # the degrees, from the separable falloff (no n x n matrix)
        m = np.ascontiguousarray(feature, dtype=np.float64)
        deg = _activation_degrees(m, _gauss_1d(h, sigma), _gauss_1d(w, sigma)).ravel()
        return equilibrium(None, reversible_form=deg, solver=solver).reshape(h, w)
    m = feature.ravel().astype(np.float64)
    wts = np.abs(m[:, None] - m[None, :]) * _falloff(h, w, sigma)
    return equilibrium(wts, solver=solver, **kw).reshape(h, w)


def normalise_activation(
    act: np.ndarray, sigma_frac: float = 0.06, *, solver: str = "exact", **kw: object
) -> np.ndarray:
    """GBVS normalisation of an (h, w) activation map: equilibrium of ``A_i F_ij``."""
    h, w = act.shape
    sigma = float(sigma_frac * (h + w) / 2.0)
    if solver == "exact":  # F a = Gy A Gx: the separable falloff as two small products
        a2 = np.asarray(act, dtype=np.float64)
        fa = _gauss_1d(h, sigma) @ a2 @ _gauss_1d(w, sigma)
        return equilibrium(None, reversible_form=(a2 * fa).ravel(), solver=solver).reshape(h, w)
    a = act.ravel().astype(np.float64)
    wts = a[:, None] * _falloff(h, w, sigma)
    return equilibrium(wts, solver=solver, **kw).reshape(h, w)


def attenuate_borders(data: np.ndarray, border: int) -> np.ndarray:
    """Linearly attenuate ``border`` pixels on every side (``attenuateBordersGBVS``).

    Row/column ``i`` from an edge (0-based, ``i < border``) is multiplied by
    ``(i + 1) / (border + 1)``; a border wider than half the map is cut to
    ``floor(side / 2)`` (Walther's SaliencyToolbox, used by the GBVS release).

    Examples
    --------
    >>> attenuate_borders(np.ones((1, 5)), 2).tolist()
    [[1.0, 1.0, 1.0, 1.0, 1.0]]
    >>> attenuate_borders(np.ones((5, 5)), 2)[2].round(3).tolist()
    [0.333, 0.667, 1.0, 0.667, 0.333]
    """
    out = np.array(data, dtype=np.float64, copy=True)
    h, w = out.shape
    b = min(int(border), h // 2, w // 2)
    if b < 1:
        return out
    c = np.arange(1, b + 1) / (b + 1.0)
    out[:b] *= c[:, None]
    out[h - 1 - np.arange(b)] *= c[:, None]
    out[:, :b] *= c[None, :]
    out[:, w - 1 - np.arange(b)] *= c[None, :]
    return out


def _pyramid(img: np.ndarray, levels: tuple[int, ...]) -> dict[int, np.ndarray]:
    import cv2

    out: dict[int, np.ndarray] = {}
    cur = img
    for level in range(1, max(levels) + 1):
        if level > 1 and min(cur.shape[:2]) >= 4:
            cur = cv2.pyrDown(cur)
        if level in levels:
            out[level] = cur
    return out


def _gabor_energy(gray: np.ndarray, theta_rad: float) -> np.ndarray:
    """Gabor energy (quadrature pair, GBVS defaults: std 2 px, elongation 2, period pi px)."""
    import cv2

    k0 = cv2.getGaborKernel((9, 9), 2.0, theta_rad, np.pi, 0.5, 0.0, ktype=cv2.CV_64F)
    k1 = cv2.getGaborKernel((9, 9), 2.0, theta_rad, np.pi, 0.5, np.pi / 2, ktype=cv2.CV_64F)
    k0 -= k0.mean()
    r0 = cv2.filter2D(gray, cv2.CV_64F, k0, borderType=cv2.BORDER_REFLECT)
    r1 = cv2.filter2D(gray, cv2.CV_64F, k1, borderType=cv2.BORDER_REFLECT)
    return np.sqrt(r0 * r0 + r1 * r1)


def feature_maps(
    image: np.ndarray,
    *,
    map_shape: tuple[int, int],
    levels: tuple[int, ...] = (2, 3, 4),
    gabor_angles_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0),
    border_px: int = 13,
) -> dict[str, list[np.ndarray]]:
    """GBVS raw feature maps per channel (``"D"``, ``"I"``, ``"O"``), each of ``map_shape``.

    Orientation maps are attenuated over ``border_px`` at their pyramid level
    (0: not at all), as the release's ``O_orientation`` does.
    """
    import cv2

    rgb = as_rgb_uint8(image).astype(np.float64) / 255.0
    dkl = rgb @ _DKL.T
    pyr = _pyramid(np.ascontiguousarray(dkl), tuple(levels))
    hm, wm = map_shape

    def to_map(x: np.ndarray) -> np.ndarray:
        return cv2.resize(x, (wm, hm), interpolation=cv2.INTER_AREA if x.shape[0] > hm else 1)

    maps: dict[str, list[np.ndarray]] = {"D": [], "I": [], "O": []}
    for level in sorted(pyr):
        p = pyr[level]
        lum = np.ascontiguousarray(p[:, :, 0])
        maps["I"].append(to_map(lum))
        maps["D"].append(to_map(np.ascontiguousarray(p[:, :, 1])))
        maps["D"].append(to_map(np.ascontiguousarray(p[:, :, 2])))
        for ang in gabor_angles_deg:
            energy = _gabor_energy(lum, np.deg2rad(ang))
            maps["O"].append(to_map(attenuate_borders(energy, border_px)))
    return maps


def gbvs_saliency(
    image: np.ndarray,
    *,
    max_map_side: int = 32,
    levels: tuple[int, ...] = (2, 3, 4),
    sigma_frac_act: float = 0.15,
    sigma_frac_norm: float = 0.06,
    gabor_angles_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0),
    blur_frac: float = 0.02,
    normalisation: str = "power",
    border_orientation_px: int = 13,
    border_master_px: int = 4,
    solver: str = "exact",
    max_iter: int = 1000,
    tol: float = 1e-10,
    return_master: bool = False,
) -> np.ndarray:
    """GBVS saliency map of an image.

    Parameters
    ----------
    image
        (H, W[, 3]) ``uint8`` or float in [0, 1]; greyscale stored as R=G=B is fine.
    max_map_side
        Larger side of the master map, pixels (32).
    levels
        Pyramid levels the features are taken from (level 1 = the image).
    sigma_frac_act, sigma_frac_norm
        Falloff sigma of the activation / normalisation graphs as a fraction
        of the mean master-map side.
    gabor_angles_deg
        Orientations of the Gabor channel, degrees.
    blur_frac
        Sigma of the final blur as a fraction of the master map's larger side.
    normalisation
        ``"power"``: ``A.^1.5`` (the release's default); ``"graph"``: the
        equilibrium of the normalisation chain (the paper's section 2.3).
    border_orientation_px, border_master_px
        Linear border attenuation of the Gabor maps and of the master map,
        pixels (13 and 4 in the release; 0 turns it off).
    solver
        ``"exact"`` (closed-form equilibria) or ``"power"`` (capped power iteration).
    max_iter, tol
        Cap and L1 stopping tolerance of the power iteration.
    return_master
        Return the blurred master map (larger side ``max_map_side``) instead of
        the map resized to the image.

    Returns
    -------
    numpy.ndarray
        (H, W) float64 saliency in [0, 1] (ones for an image without any contrast).

    Examples
    --------
    >>> img = np.full((64, 64, 3), 40, np.uint8); img[20:40, 24:44] = (220, 30, 30)
    >>> s = gbvs_saliency(img)
    >>> s.shape, bool(s[30, 34] > s[3, 3])
    ((64, 64), True)
    """
    import cv2

    if normalisation not in NORMALISATIONS:
        raise ValueError(f"unknown GBVS normalisation {normalisation!r}; expected power or graph")
    rgb = as_rgb_uint8(image)
    h, w = rgb.shape[:2]
    scale = max_map_side / max(h, w)
    hm, wm = max(1, round(h * scale)), max(1, round(w * scale))
    maps = feature_maps(
        rgb,
        map_shape=(hm, wm),
        levels=levels,
        gabor_angles_deg=gabor_angles_deg,
        border_px=border_orientation_px,
    )
    kw = {"solver": solver, "max_iter": max_iter, "tol": tol}
    master = np.zeros((hm, wm))
    for channel_maps in maps.values():
        acc = np.zeros((hm, wm))
        for fmap in channel_maps:
            # flat (up to OpenCV's float32 pyramid rounding): no edges, no information
            if np.ptp(fmap) <= 1e-6 * max(1.0, float(np.abs(fmap).max())):
                continue
            act = activation(fmap, sigma_frac_act, **kw)
            if normalisation == "power":
                acc += act**1.5
            else:
                acc += normalise_activation(act, sigma_frac_norm, **kw)
        master += acc / len(channel_maps)
    master = attenuate_borders(master, border_master_px)
    if not np.all(np.isfinite(master)):
        raise NumericalError("gbvs: master map contains NaN or Inf")
    sigma = blur_frac * max(hm, wm)
    if sigma > 0:
        master = cv2.GaussianBlur(master, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    if return_master:
        return normalise_map(master)
    full = cv2.resize(master, (w, h), interpolation=cv2.INTER_CUBIC)
    return normalise_map(full)

"""Portilla-Simoncelli statistics on pyrtools' complex steerable pyramid, and their imposition.

Portilla and Simoncelli (2000) describe a texture by (their sec. 3):

1. marginal statistics: the pixels' mean, variance, skewness, kurtosis,
   minimum and maximum, the skewness and kurtosis of the low-passed images
   at every scale, and the variance of the high-pass residual;
2. the central ``Na x Na`` auto-correlation of the low-passed images;
3. coefficient magnitudes: the central auto-correlation of each subband's
   magnitude, their correlations across orientations at one scale and with
   the orientations of the next coarser scale (the parents);
4. cross-scale phase statistics: the correlation of the real parts of a
   scale's subbands with the real and imaginary parts of the parents' phase-
   doubled coefficients.

The pyramid is :class:`pyrtools.pyramids.SteerablePyramidFreq` with
``is_complex=True`` (a maintained implementation; the statistics and their
imposition are ours). A parent band is brought to its children's size by
Fourier interpolation (:func:`expand`); phase doubling is ``p^2 / |p|``.

Imposition follows PS's projections, one statistic at a time, each a small
change of the coefficients towards the target: moments by a step along the
moment's gradient with the step found by a bounded scalar search
(:func:`impose_skew_kurtosis`, like PS's ``modskew``/``modkurt``),
covariances by the linear map of least change (:func:`adjust_covariance`,
like PS's ``adjustCorr1s``/``adjustCorr2s``), auto-correlations by reshaping
the power spectrum (:func:`impose_autocorrelation`, an alternating
projection where PS's ``modacor22`` solves for a filter). Applied in turn
and repeated, they move every statistic towards its target; a texture whose
statistics are already the targets is a fixed point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: PS's auto-correlation window (Na = 7 in their experiments).
PS_AUTOCORR_WINDOW = 7


def window_size(shape: tuple[int, ...], na: int = PS_AUTOCORR_WINDOW) -> int:
    """Largest odd window ``<= na`` that fits inside an image of ``shape``."""
    w = min(na, min(shape) - 1 if min(shape) % 2 == 0 else min(shape))
    w = max(1, w)
    return w if w % 2 == 1 else w - 1


def moments(x: np.ndarray) -> tuple[float, float, float, float]:
    """Mean, variance, skewness and kurtosis (not excess) of the values of ``x``."""
    x = np.asarray(x, np.float64).ravel()
    m = float(x.mean())
    c = x - m
    v = float(np.mean(c * c))
    if v <= 0:
        return m, 0.0, 0.0, 3.0
    return m, v, float(np.mean(c**3) / v**1.5), float(np.mean(c**4) / v**2)


def central(a: np.ndarray, na: int) -> np.ndarray:
    """The central ``na x na`` part of an odd-sized square window."""
    h = (a.shape[0] - na) // 2
    return a[h : h + na, h : h + na] if h > 0 else a


def autocorrelation(x: np.ndarray, na: int) -> np.ndarray:
    """Central ``na x na`` circular auto-correlation of ``x - mean(x)``, divided by the size."""
    c = np.asarray(x, np.float64) - np.mean(x)
    power = np.abs(np.fft.fft2(c)) ** 2 / c.size
    ac = np.fft.fftshift(np.real(np.fft.ifft2(power)))
    cy, cx, h = ac.shape[0] // 2, ac.shape[1] // 2, na // 2
    return ac[cy - h : cy + h + 1, cx - h : cx + h + 1]


def impose_autocorrelation(x: np.ndarray, target: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Move the central auto-correlation of ``x`` to ``target`` (mean and phases kept).

    Alternates between the auto-correlation with its central window replaced
    by ``target`` and the nearest non-negative power spectrum, rescaling the
    Fourier magnitudes of ``x`` (the phases stay).
    """
    x = np.asarray(x, np.float64)
    target = central(target, min(target.shape[0], window_size(x.shape)))
    na = target.shape[0]
    mean = float(x.mean())
    c = x - mean
    cy, cx, h = x.shape[0] // 2, x.shape[1] // 2, na // 2
    win = (slice(cy - h, cy + h + 1), slice(cx - h, cx + h + 1))
    for _ in range(iterations):
        F = np.fft.fft2(c)
        power = np.abs(F) ** 2 / c.size
        ac = np.fft.fftshift(np.real(np.fft.ifft2(power)))
        ac[win] = target
        new = np.maximum(np.real(np.fft.fft2(np.fft.ifftshift(ac))), 0.0)
        scale = np.sqrt(new / np.maximum(power, 1e-300 + 1e-30 * power.max()))
        c = np.real(np.fft.ifft2(F * scale))
    return c + mean


def _orthogonal_step(c: np.ndarray, g: np.ndarray, *others: np.ndarray) -> np.ndarray:
    """``g`` without its mean and its components along ``c`` and ``others``, at the RMS of ``c``.

    Orthogonal to the mean and ``c`` (the variance direction) the step keeps
    both to first order; orthogonal to the other moment's gradient too, it
    keeps that moment to first order.
    """
    g = g - g.mean()
    for b in (c, *others):
        b = b - b.mean()
        bb = float(np.dot(b, b))
        if bb > 0:
            g = g - (np.dot(g, b) / bb) * b
    cc = float(np.dot(c, c))
    rg = float(np.sqrt(np.mean(g * g)))
    return g * (np.sqrt(cc / c.size) / rg) if rg > 0 else g


def _set_moment(c: np.ndarray, g: np.ndarray, which: int, target: float) -> np.ndarray:
    """``c + t g`` (variance restored) with the moment at ``target``, ``t`` the root nearest 0.

    The moment is not monotone in ``t``: like PS (who take the polynomial root
    of least magnitude) the smallest step that reaches the target is taken;
    without a root, the step that comes closest.
    """
    from scipy.optimize import brentq

    v = float(np.mean(c * c))

    # c and g have zero mean, so the moments of c + t g are polynomials in t
    # (as in PS): mean((c + t g)^p) = sum_j binom(p, j) mean(c^(p-j) g^j) t^j
    cross = {(i, j): float(np.mean(c**i * g**j)) for i in range(5) for j in range(5) if i + j <= 4}

    def power_mean(p: int, steps: np.ndarray) -> np.ndarray:
        from math import comb

        return sum(comb(p, j) * cross[(p - j, j)] * steps**j for j in range(p + 1))

    def errors(steps: np.ndarray) -> np.ndarray:
        vy = np.maximum(power_mean(2, steps), 1e-300)
        m = power_mean(3, steps) / vy**1.5 if which == 3 else power_mean(4, steps) / vy**2
        return m - target

    def error(step: float) -> float:
        return float(errors(np.array([step]))[0])

    e0 = error(0.0)
    if e0 == 0.0:
        return c
    steps = np.linspace(-1.0, 1.0, 81)
    errs = errors(steps)
    change = np.nonzero(errs[:-1] * errs[1:] <= 0)[0]
    if change.size:
        i = int(change[np.argmin(np.abs(steps[change] + steps[change + 1]))])
        lo, hi = steps[i], steps[i + 1]
        step = float(lo if errs[i] == 0 else brentq(error, lo, hi, xtol=1e-12))
    else:
        step = float(steps[int(np.argmin(np.abs(errs)))])
        if abs(error(step)) >= abs(e0):
            return c
    y = c + step * g
    y = y - y.mean()
    return y * np.sqrt(v / max(float(np.mean(y * y)), 1e-300))


def impose_skew_kurtosis(
    x: np.ndarray,
    skew: float | None,
    kurtosis: float | None,
    *,
    mean: float | None = None,
    variance: float | None = None,
) -> np.ndarray:
    """Set the skewness and kurtosis (and optionally mean and variance) of ``x``.

    Each moment is changed by one step along its gradient made orthogonal to
    the mean and the variance directions; the step length is the bounded
    scalar minimiser of the squared moment error (PS's ``modskew`` and
    ``modkurt`` solve the same one-dimensional problem by polynomial roots).

    Examples
    --------
    >>> x = np.random.default_rng(0).standard_normal(4000)
    >>> y = impose_skew_kurtosis(x, 1.0, None)
    >>> round(moments(y)[2], 3), round(moments(y)[1] / moments(x)[1], 6)
    (1.0, 1.0)
    """
    x = np.asarray(x, np.float64)
    shape = x.shape
    m0, v0, _, _ = moments(x)
    c = x.ravel() - m0
    if v0 > 0:
        for _ in range(2 if skew is not None and kurtosis is not None else 1):
            # each step is orthogonal to the other moment's gradient, and both run twice
            if skew is not None:
                grad_k = c**3 if kurtosis is not None else c
                c = _set_moment(c, _orthogonal_step(c, c * c, grad_k), 3, skew)
            if kurtosis is not None:
                grad_s = c * c if skew is not None else c
                c = _set_moment(c, _orthogonal_step(c, c**3, grad_s), 4, kurtosis)
    if variance is not None and v0 > 0:
        c = c * np.sqrt(variance / max(float(np.mean(c * c)), 1e-300))
    return (c + (m0 if mean is None else mean)).reshape(shape)


def _sqrtm(A: np.ndarray, inverse: bool = False) -> np.ndarray:
    w, V = np.linalg.eigh((A + A.T) / 2)
    top = max(float(w.max()), 0.0) if w.size else 0.0
    keep = w > 1e-12 * top
    w = np.where(keep, np.maximum(w, 0.0), 0.0)
    root = np.where(keep, 1.0 / np.sqrt(np.where(keep, w, 1.0)), 0.0) if inverse else np.sqrt(w)
    return (V * root) @ V.T


def adjust_covariance(
    X: np.ndarray,
    Cx: np.ndarray,
    Y: np.ndarray | None = None,
    Cxy: np.ndarray | None = None,
) -> np.ndarray:
    """Least-change linear map of the zero-mean columns ``X`` (N, k) to covariance ``Cx``.

    With ``Y`` (N, l) also the cross-covariance ``X^T Y / N = Cxy`` (k, l), ``Y``
    unchanged (PS's ``adjustCorr2s``): ``X' = Xr M + Y Cy^-1 Cxy^T``, ``Xr`` the
    part of ``X`` orthogonal to ``Y`` and ``M`` the symmetric map of least
    change taking its covariance to ``Cx - Cxy Cy^-1 Cxy^T`` (clipped to
    positive semi-definite). Without ``Y`` the map takes ``X``'s covariance to
    ``Cx`` (``adjustCorr1s``).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> X = rng.standard_normal((500, 3))
    >>> X -= X.mean(axis=0)
    >>> C = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 1.0]])
    >>> bool(np.allclose(adjust_covariance(X, C).T @ adjust_covariance(X, C) / 500, C))
    True
    """
    N = X.shape[0]
    G = None
    T = np.asarray(Cx, np.float64)
    Xr = X
    if Y is not None and Cxy is not None and Y.shape[1]:
        Cy_inv = _sqrtm(Y.T @ Y / N, inverse=True)
        Cy_inv = Cy_inv @ Cy_inv
        Xr = X - Y @ (Cy_inv @ (Y.T @ X / N))
        G = Cy_inv @ Cxy.T
        T = T - Cxy @ Cy_inv @ Cxy.T
    A = Xr.T @ Xr / N
    A_half, A_ihalf = _sqrtm(A), _sqrtm(A, inverse=True)
    M = A_ihalf @ _sqrtm(A_half @ T @ A_half) @ A_ihalf
    out = Xr @ M
    return out + Y @ G if G is not None and Y is not None else out


def expand(band: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Fourier interpolation of a (complex) band to ``shape`` (zero-padded spectrum)."""
    h, w = band.shape
    H, W = shape
    F = np.fft.fftshift(np.fft.fft2(band))
    out = np.zeros((H, W), np.complex128)
    y0, x0 = H // 2 - h // 2, W // 2 - w // 2  # the zero frequency stays centred
    out[y0 : y0 + h, x0 : x0 + w] = F
    res = np.fft.ifft2(np.fft.ifftshift(out)) * (H * W) / (h * w)
    return res if np.iscomplexobj(band) else np.real(res)


def double_phase(z: np.ndarray) -> np.ndarray:
    """``z^2 / |z|``: the magnitude of ``z`` with its phase doubled (0 where ``z`` is 0)."""
    mag = np.abs(z)
    return np.where(mag > 0, z * z / np.where(mag > 0, mag, 1.0), 0.0)


@dataclass
class PSStatistics:
    """The Portilla-Simoncelli statistics of one image (see the module docstring)."""

    pixel: tuple[float, float, float, float]
    pixel_range: tuple[float, float]
    highpass_variance: float
    lowpass_moments: list[tuple[float, float, float, float]]
    lowpass_autocorr: list[np.ndarray]
    magnitude_means: list[np.ndarray]
    magnitude_autocorr: list[list[np.ndarray]]
    magnitude_cov: list[np.ndarray]
    magnitude_parent_cov: list[np.ndarray]
    real_cov: list[np.ndarray]
    real_parent_cov: list[np.ndarray]
    extra: dict[str, Any] = field(default_factory=dict)


def pyramid(image: np.ndarray, height: int, order: int) -> Any:
    """The complex steerable pyramid of ``image`` (pyrtools)."""
    import pyrtools as pt

    return pt.pyramids.SteerablePyramidFreq(
        np.asarray(image, np.float64), height=height, order=order, is_complex=True
    )


def lowpass_image(pyr: Any, scale: int) -> np.ndarray:
    """The image reconstructed from the low-pass residual and the bands coarser than ``scale``.

    ``scale == height``: the low-pass residual alone (upsampled to full size).
    """
    levels = [*range(scale, pyr.num_scales), "residual_lowpass"]
    return np.asarray(pyr.recon_pyr(levels=levels), np.float64)


def _bands(pyr: Any, s: int) -> np.ndarray:
    return np.stack([pyr.pyr_coeffs[(s, o)] for o in range(pyr.num_orientations)], axis=-1)


def _parent(pyr: Any, s: int, shape: tuple[int, int]) -> np.ndarray | None:
    if s + 1 >= pyr.num_scales:
        return None
    return np.stack(
        [expand(pyr.pyr_coeffs[(s + 1, o)], shape) for o in range(pyr.num_orientations)], axis=-1
    )


def _columns(a: np.ndarray) -> np.ndarray:
    flat = a.reshape(-1, a.shape[-1])
    return flat - flat.mean(axis=0)


def ps_statistics(image: np.ndarray, height: int, order: int = 3) -> PSStatistics:
    """Measure the PS statistics of ``image`` with a ``height``-scale pyramid."""
    pyr = pyramid(image, height, order)
    na = window_size(image.shape)
    lp_moments, lp_ac = [], []
    for s in range(height, -1, -1):  # coarse to fine: residual, then each scale's low-pass
        L = lowpass_image(pyr, s) if s < height else lowpass_image(pyr, height)
        lp_moments.append(moments(L))
        lp_ac.append(autocorrelation(L, na))
    mag_means, mag_ac, mag_cov, mag_par, re_cov, re_par = [], [], [], [], [], []
    for s in range(height):
        B = _bands(pyr, s)
        mag = np.abs(B)
        na_s = window_size(B.shape[:2])
        mag_means.append(mag.reshape(-1, mag.shape[-1]).mean(axis=0))
        mag_ac.append([autocorrelation(mag[..., o], na_s) for o in range(mag.shape[-1])])
        M = _columns(mag)
        mag_cov.append(M.T @ M / M.shape[0])
        R = _columns(np.real(B))
        re_cov.append(R.T @ R / R.shape[0])
        P = _parent(pyr, s, B.shape[:2])
        if P is None:
            mag_par.append(np.zeros((B.shape[-1], 0)))
            re_par.append(np.zeros((B.shape[-1], 0)))
            continue
        Pm = _columns(np.abs(P))
        mag_par.append(M.T @ Pm / M.shape[0])
        D = double_phase(P)
        Pr = _columns(np.concatenate([np.real(D), np.imag(D)], axis=-1))
        re_par.append(R.T @ Pr / R.shape[0])
    return PSStatistics(
        pixel=moments(image),
        pixel_range=(float(np.min(image)), float(np.max(image))),
        highpass_variance=float(np.var(pyr.pyr_coeffs["residual_highpass"])),
        lowpass_moments=lp_moments,
        lowpass_autocorr=lp_ac,
        magnitude_means=mag_means,
        magnitude_autocorr=mag_ac,
        magnitude_cov=mag_cov,
        magnitude_parent_cov=mag_par,
        real_cov=re_cov,
        real_parent_cov=re_par,
    )


def _add_lowpass_change(pyr: Any, delta: np.ndarray, scale: int, height: int, order: int) -> None:
    """Add the part of image ``delta`` at one scale to ``pyr`` (``scale == height``: the residual).

    Only the scale being processed changes, so the low-passed images of the
    coarser scales (already imposed) stay as they are.
    """
    d = pyramid(delta, height, order)
    if scale == height:
        pyr.pyr_coeffs["residual_lowpass"] = (
            pyr.pyr_coeffs["residual_lowpass"] + d.pyr_coeffs["residual_lowpass"]
        )
        return
    for o in range(pyr.num_orientations):
        pyr.pyr_coeffs[(scale, o)] = pyr.pyr_coeffs[(scale, o)] + d.pyr_coeffs[(scale, o)]


def impose_ps_statistics(
    image: np.ndarray, target: PSStatistics, height: int, order: int = 3
) -> np.ndarray:
    """One pass of PS's projections of ``image`` onto the statistics ``target``, coarse to fine."""
    pyr = pyramid(image, height, order)
    # the low-pass residual: auto-correlation, skewness and kurtosis of its image
    L = lowpass_image(pyr, height)
    m = target.lowpass_moments[0]
    L_new = impose_autocorrelation(L, target.lowpass_autocorr[0])
    L_new = impose_skew_kurtosis(L_new, m[2], m[3], variance=m[1])
    _add_lowpass_change(pyr, L_new - L, height, height, order)
    for s in range(height - 1, -1, -1):
        B = _bands(pyr, s)
        shape = B.shape[:2]
        k = B.shape[-1]
        mag, phase = np.abs(B), np.angle(B)
        P = _parent(pyr, s, shape)
        # magnitudes: auto-correlation per band, then orientation and parent covariances
        for o in range(k):
            mag[..., o] = impose_autocorrelation(mag[..., o], target.magnitude_autocorr[s][o])
        M = _columns(mag)
        Pm = None if P is None else _columns(np.abs(P))
        M = adjust_covariance(M, target.magnitude_cov[s], Pm, target.magnitude_parent_cov[s])
        mag = np.maximum(M.reshape(mag.shape) + target.magnitude_means[s], 0.0)
        B = mag * np.exp(1j * phase)
        # phase: real parts against the phase-doubled parents
        R = np.real(B).reshape(-1, k)
        r_mean = R.mean(axis=0)
        Pr = None
        if P is not None:
            D = double_phase(P)
            Pr = _columns(np.concatenate([np.real(D), np.imag(D)], axis=-1))
        R = adjust_covariance(R - r_mean, target.real_cov[s], Pr, target.real_parent_cov[s])
        B = (R + r_mean).reshape(B.shape) + 1j * np.imag(B)
        for o in range(k):
            pyr.pyr_coeffs[(s, o)] = B[..., o]
        # the low-passed image at this scale: auto-correlation, skewness, kurtosis
        L = lowpass_image(pyr, s)
        m = target.lowpass_moments[height - s]
        L_new = impose_autocorrelation(L, target.lowpass_autocorr[height - s])
        L_new = impose_skew_kurtosis(L_new, m[2], m[3], variance=m[1])
        _add_lowpass_change(pyr, L_new - L, s, height, order)
    out = np.real(np.asarray(pyr.recon_pyr(), np.complex128))
    m = target.pixel
    out = impose_skew_kurtosis(out, m[2], m[3], mean=m[0], variance=m[1])
    # the high-pass residual's variance, last (the pixel step changes it a little)
    final = pyramid(out, height, order)
    v = float(np.var(final.pyr_coeffs["residual_highpass"]))
    if v > 0:
        highpass = np.real(np.asarray(final.recon_pyr(levels="residual_highpass"), np.complex128))
        out = out + (np.sqrt(target.highpass_variance / v) - 1.0) * highpass
    return np.clip(out, *target.pixel_range)

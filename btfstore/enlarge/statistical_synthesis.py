"""Statistical synthesis step (after Portilla and Simoncelli 2000) on Sigma V^T images.

Texture optimisation averages overlapping neighbourhoods and so loses
high-frequency detail; following Ruiters et al. (2010), Steinhausen et al.
restore it with a steerable-pyramid statistics step. Each component image of
the synthesised ``Sigma V^T`` (k, H, W) is decomposed with the steerable
pyramid of :mod:`pyrtools` (``SteerablePyramidFreq``, ``order + 1``
orientations, ``height`` scales) and its statistics are moved to those of the
same component of the exemplar (the sample's Sigma V^T), starting from the
synthesised image rather than from noise (so the large-scale structure stays).

Subset of the Portilla-Simoncelli statistics that is matched, per component
image:

- the full marginal distribution (histogram; this includes PS's variance,
  skewness and kurtosis) of every oriented band-pass subband (or of the
  ``matched_scales`` finest scales) and of the high-pass residual;
- the pixel range (min, max) of the reconstructed image.

Not matched: the low-pass residual (it carries the structure the constraint
images control), the pixel mean/variance/skewness/kurtosis (likewise), the
auto-correlation of the low-pass bands, the correlations of coefficient
magnitudes across orientations and scales, the cross-scale phase statistics
and any cross-component correlation. The steps are repeated ``iterations``
times (projection onto the matched sets in turn, as in Heeger and Bergen
1995 and PS).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError


def match_histogram(values: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Map ``values`` monotonically so their distribution is that of ``reference``.

    The k-th smallest of N values gets the reference quantile at k / (N - 1)
    (linear interpolation between reference order statistics), so sizes may
    differ and ties keep their order.

    Examples
    --------
    >>> match_histogram(np.array([3.0, 1.0, 2.0]), np.array([10.0, 30.0, 20.0, 40.0]))
    array([40., 10., 25.])
    """
    flat = values.ravel()
    order = np.argsort(flat, kind="stable")
    ref = np.sort(reference.ravel())
    q = np.linspace(0.0, 1.0, flat.size) if flat.size > 1 else np.array([0.5])
    out = np.empty_like(flat, dtype=np.float64)
    out[order] = np.interp(q, np.linspace(0.0, 1.0, ref.size), ref)
    return out.reshape(values.shape)


def pyramid_height(shape: tuple[int, int], height: int | None) -> int:
    """Scales of the pyramid: ``height`` or as many as keep bands >= 4 texels (at most 4)."""
    auto = max(1, int(np.floor(np.log2(min(shape)))) - 2)
    return min(auto, 4) if height is None else max(1, min(int(height), auto))


def synthesise_channel(
    image: np.ndarray,
    exemplar: np.ndarray,
    *,
    height: int | None = None,
    order: int = 3,
    iterations: int = 2,
    matched_scales: int | None = None,
) -> np.ndarray:
    """One component image with the exemplar's subband marginals and pixel range."""
    import pyrtools as pt

    smallest = (min(image.shape[0], exemplar.shape[0]), min(image.shape[1], exemplar.shape[1]))
    hgt = pyramid_height(smallest, height)
    ref = pt.pyramids.SteerablePyramidFreq(exemplar, height=hgt, order=order)
    targets = {
        k: v
        for k, v in ref.pyr_coeffs.items()
        if k == "residual_highpass"
        or (isinstance(k, tuple) and (matched_scales is None or k[0] < matched_scales))
    }
    lo, hi = float(exemplar.min()), float(exemplar.max())
    out = np.asarray(image, np.float64)
    for _ in range(iterations):
        pyr = pt.pyramids.SteerablePyramidFreq(out, height=hgt, order=order)
        for key, target in targets.items():
            pyr.pyr_coeffs[key] = match_histogram(pyr.pyr_coeffs[key], target)
        out = np.clip(np.asarray(pyr.recon_pyr(), np.float64), lo, hi)
    return out


def statistical_synthesis(
    image: np.ndarray,
    exemplar: np.ndarray,
    *,
    height: int | None = None,
    order: int = 3,
    iterations: int = 2,
    components: Sequence[int] | None = None,
    matched_scales: int | None = None,
) -> np.ndarray:
    """Restore detail of a synthesised Sigma V^T with the exemplar's pyramid statistics.

    Parameters
    ----------
    image
        (k, H, W) synthesised component images.
    exemplar
        (k, h, w) the sample's component images.
    height
        Pyramid scales (default: as many as fit, at most 4).
    order
        Steerable-filter order (``order + 1`` orientations).
    iterations
        Alternations of subband matching and reconstruction.
    components
        Components to process (default all); the others are copied.
    matched_scales
        Match only the ``matched_scales`` finest band-pass scales (and the
        high-pass residual); default every scale.

    Returns
    -------
    numpy.ndarray
        (k, H, W) float64.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> ex = rng.standard_normal((1, 32, 32))
    >>> blurred = np.full((1, 32, 32), ex.mean()) + 0.01 * rng.standard_normal((1, 32, 32))
    >>> out = statistical_synthesis(blurred, ex)
    >>> bool(out.std() > 10 * blurred.std())
    True
    """
    image = np.asarray(image, np.float64)
    exemplar = np.asarray(exemplar, np.float64)
    if image.ndim != 3 or exemplar.ndim != 3 or image.shape[0] != exemplar.shape[0]:
        raise ParameterError(
            f"statistical synthesis: image {image.shape} and exemplar {exemplar.shape} must be "
            "(k, y, x) with the same k"
        )
    if min(image.shape[1:] + exemplar.shape[1:]) < 8:
        raise ParameterError(
            f"statistical synthesis: images of {image.shape[1:]} and {exemplar.shape[1:]} texels "
            "are too small for a steerable pyramid (need >= 8 x 8)"
        )
    out = image.copy()
    for c in range(image.shape[0]) if components is None else components:
        out[c] = synthesise_channel(
            image[c],
            exemplar[c],
            height=height,
            order=order,
            iterations=iterations,
            matched_scales=matched_scales,
        )
    if not np.isfinite(out).all():
        raise NumericalError("statistical synthesis produced NaN/Inf")
    return out

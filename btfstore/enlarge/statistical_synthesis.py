"""Statistical synthesis step (after Portilla and Simoncelli 2000) on Sigma V^T images.

Texture optimisation averages overlapping neighbourhoods and so loses
high-frequency detail; following Ruiters et al. (2010), Steinhausen et al.
restore it with a steerable-pyramid statistics step. Each component image of
the synthesised ``Sigma V^T`` (k, H, W) is decomposed with the steerable
pyramid of :mod:`pyrtools` (``SteerablePyramidFreq``, ``order + 1``
orientations, ``height`` scales) and its statistics are moved to those of the
same component of the exemplar (the sample's Sigma V^T), starting from the
synthesised image rather than from noise (so the large-scale structure stays).

``statistics="full"`` (the default, what the paper uses: "Statistical
Synthesis as introduced by Portilla and Simoncelli [Por00]") imposes the PS
statistics of :mod:`btfstore.enlarge.ps_statistics` per component image:
pixel mean, variance, skewness, kurtosis and range; skewness, kurtosis and
central auto-correlation of the low-passed image at every scale (the low-pass
residual included); the high-pass residual's variance; each subband
magnitude's mean and central auto-correlation; magnitude correlations across
orientations and with the parent scale; and the real parts' correlations
across orientations and with the phase-doubled parents. Not imposed: PS's
statistics are per grey image, so correlations *between* component images
(the colour channels of PS's colour extension) are not matched; the
components of an SVD are uncorrelated over the sample by construction.

``statistics="subset"`` (the earlier behaviour) matches, per component image:

- the full marginal distribution (histogram; this includes PS's variance,
  skewness and kurtosis) of every oriented band-pass subband (or of the
  ``matched_scales`` finest scales) and of the high-pass residual;
- the pixel range (min, max) of the reconstructed image.

and nothing else (no low-pass statistics, auto-correlations, magnitude or
phase correlations). Either way the steps are repeated ``iterations`` times
(projection onto the matched sets in turn, as in Heeger and Bergen 1995 and
PS), starting from the synthesised image.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError

#: Statistic sets of :func:`statistical_synthesis`.
STATISTICS_CHOICES = ("full", "subset")


def check_statistics_choice(statistics: str) -> str:
    """Validate a statistics-set name."""
    if statistics not in STATISTICS_CHOICES:
        raise ParameterError(
            f"statistical synthesis: unknown statistics {statistics!r}; choose "
            f"{'|'.join(STATISTICS_CHOICES)}"
        )
    return statistics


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


def even_padded(image: np.ndarray) -> np.ndarray:
    """``image`` with one reflected row / column added to an odd side.

    pyrtools' steerable pyramid reconstructs odd-sized images only
    approximately (errors of 0.2-0.3 of the values measured on 17 x 19 noise),
    so odd sides are padded to even ones and cropped after synthesis.
    """
    ph, pw = image.shape[0] % 2, image.shape[1] % 2
    if not (ph or pw):
        return np.asarray(image, np.float64)
    return np.pad(np.asarray(image, np.float64), ((0, ph), (0, pw)), mode="reflect")


def synthesise_channel(
    image: np.ndarray,
    exemplar: np.ndarray,
    *,
    height: int | None = None,
    order: int = 3,
    iterations: int = 2,
    matched_scales: int | None = None,
    statistics: str = "full",
) -> np.ndarray:
    """One component image with the exemplar's PS statistics (or subband marginals)."""
    import pyrtools as pt

    shape = image.shape
    image, exemplar = even_padded(image), even_padded(exemplar)
    smallest = (min(image.shape[0], exemplar.shape[0]), min(image.shape[1], exemplar.shape[1]))
    hgt = pyramid_height(smallest, height)
    if statistics == "full":
        from .ps_statistics import impose_ps_statistics, ps_statistics

        target = ps_statistics(exemplar, hgt, order)
        out = np.asarray(image, np.float64)
        for _ in range(iterations):
            out = impose_ps_statistics(out, target, hgt, order)
        return out[: shape[0], : shape[1]]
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
    return out[: shape[0], : shape[1]]


def statistical_synthesis(
    image: np.ndarray,
    exemplar: np.ndarray,
    *,
    height: int | None = None,
    order: int = 3,
    iterations: int = 2,
    components: Sequence[int] | None = None,
    matched_scales: int | None = None,
    statistics: str = "full",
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
        ``statistics="subset"`` only: match only the ``matched_scales`` finest
        band-pass scales (and the high-pass residual); default every scale.
    statistics
        ``"full"``: the PS statistics (:mod:`.ps_statistics`); ``"subset"``:
        subband histograms and the pixel range only.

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
    check_statistics_choice(statistics)
    out = image.copy()
    for c in range(image.shape[0]) if components is None else components:
        out[c] = synthesise_channel(
            image[c],
            exemplar[c],
            height=height,
            order=order,
            iterations=iterations,
            matched_scales=matched_scales,
            statistics=statistics,
        )
    if not np.isfinite(out).all():
        raise NumericalError("statistical synthesis produced NaN/Inf")
    return out

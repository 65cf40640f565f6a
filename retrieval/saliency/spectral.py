"""Spectral-residual saliency (Hou & Zhang, CVPR 2007): the fast comparison model.

Same interface as :func:`retrieval.saliency.gbvs.gbvs_saliency`: an image in,
an (H, W) float64 map in [0, 1] out (a flat map is returned as ones).
"""

from __future__ import annotations

import numpy as np

from ..imageio import as_rgb_uint8, to_gray
from ..weights import normalise_map


def spectral_residual_saliency(
    image: np.ndarray, *, work_side: int = 64, blur_sigma_px: float = 2.5
) -> np.ndarray:
    """Saliency from the residual of the log amplitude spectrum.

    Parameters
    ----------
    image
        (H, W[, 3]) image, ``uint8`` or float in [0, 1].
    work_side
        Larger side of the working resolution, pixels (Hou & Zhang use 64).
    blur_sigma_px
        Standard deviation of the final Gaussian blur at working resolution, pixels.

    Returns
    -------
    numpy.ndarray
        (H, W) float64 in [0, 1].

    Examples
    --------
    >>> img = np.random.default_rng(0).integers(0, 255, (40, 30, 3)).astype(np.uint8)
    >>> s = spectral_residual_saliency(img)
    >>> s.shape, float(s.min()), float(s.max())
    ((40, 30), 0.0, 1.0)
    """
    import cv2

    rgb = as_rgb_uint8(image)
    h, w = rgb.shape[:2]
    gray = to_gray(rgb)
    scale = work_side / max(h, w)
    wh, ww = max(1, round(h * scale)), max(1, round(w * scale))
    small = cv2.resize(gray, (ww, wh), interpolation=cv2.INTER_AREA)
    spec = np.fft.fft2(small)
    amp = np.abs(spec)
    log_amp = np.log(amp + 1e-12)
    phase = np.angle(spec)
    residual = log_amp - cv2.blur(log_amp, (3, 3), borderType=cv2.BORDER_REFLECT)
    sal = np.abs(np.fft.ifft2(np.exp(residual + 1j * phase))) ** 2
    sal = cv2.GaussianBlur(sal, (0, 0), blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    if np.ptp(gray) <= 1e-9:  # no contrast at all: a flat map
        sal = np.zeros_like(sal)
    return normalise_map(cv2.resize(sal, (w, h), interpolation=cv2.INTER_LINEAR))

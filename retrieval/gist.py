"""GIST (Oliva & Torralba 2006), following Torralba's ``LMgist`` reference code.

Grey image: by default as ``LMgist`` makes it, the mean of R, G and B, then
rescaled so its minimum is 0 and its maximum 255 (``grey="luminance"`` and
``rescale=False`` give ITU-R 601 luminance without the rescale, what
cgstore did before) -> prefiltering (log, whitening with a Gaussian
high-pass of cut-off ``fc = 4`` cycles/image, local contrast normalisation),
all in the Fourier domain -> energy of a bank of ``scales`` x ``orientations``
Gabor filters defined in the Fourier domain -> mean energy in each cell of an
``N x N`` grid. 8 x 8 cells x 4 scales x 8 orientations = 2048 dims.

Boundary. We pad like ``LMgist``: 5 px symmetric padding for the prefilter
and ``boundary_extension = 32`` px symmetric padding before the Gabor bank,
cropped afterwards. The other well-known implementation (the C code of Douze
et al., ``lear_gist``) filters the unpadded image with circular boundaries;
descriptors differ by roughly 17% between the two. ``boundary_extension=0``
gives the circular behaviour.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .imageio import as_rgb_uint8, to_gray

#: Parameters of the GIST descriptor used in de Melo et al. (stored with an index).
GIST_DEFAULTS: dict[str, object] = {
    "grid": 8,
    "orientations_per_scale": (8, 8, 8, 8),
    "prefilter_fc": 4.0,
    "boundary_extension": 32,
    "grey": "mean",
    "rescale": True,
}

#: Grey conversions: LMgist's mean of RGB, or ITU-R 601 luminance.
GIST_GREYS = ("mean", "luminance")


def gist_grey(image: np.ndarray, grey: str = "mean", rescale: bool = True) -> np.ndarray:
    """The (H, W) float64 grey image, 0-255, that GIST filters.

    Examples
    --------
    >>> gist_grey(np.array([[[10, 20, 30], [20, 40, 60]]], np.uint8)).tolist()
    [[0.0, 255.0]]
    """
    if grey not in GIST_GREYS:
        raise ValueError(f"unknown GIST grey {grey!r}; expected mean or luminance")
    if grey == "mean":
        g = as_rgb_uint8(image).astype(np.float64).mean(axis=2)
    else:
        g = to_gray(image) * 255.0
    if rescale:
        g = g - g.min()
        top = g.max()
        g = 255.0 * g / top if top > 0 else g
    return g


@lru_cache(maxsize=8)
def gabor_bank(
    height: int, width: int, orientations_per_scale: tuple[int, ...] = (8, 8, 8, 8)
) -> np.ndarray:
    """Fourier-domain Gabor transfer functions of ``LMgist``'s ``createGabor``.

    Returns
    -------
    numpy.ndarray
        (filters, height, width) float64, unshifted (DC at [0, 0]); filters are
        ordered scale-major (fine to coarse), then orientation.
    """
    params = []
    for i, n_or in enumerate(orientations_per_scale):
        for j in range(n_or):
            params.append((0.35, 0.3 / (1.85**i), 16.0 * n_or**2 / 32.0**2, np.pi / n_or * j))
    fx, fy = np.meshgrid(
        np.arange(-width // 2, width - width // 2), np.arange(-height // 2, height - height // 2)
    )
    fr = np.fft.fftshift(np.sqrt(fx**2.0 + fy**2.0))
    t = np.fft.fftshift(np.angle(fx + 1j * fy))
    bank = np.empty((len(params), height, width))
    for k, (p1, p2, p3, p4) in enumerate(params):
        tr = t + p4
        tr = tr + 2 * np.pi * (tr < -np.pi) - 2 * np.pi * (tr > np.pi)
        bank[k] = np.exp(-10.0 * p1 * (fr / width / p2 - 1.0) ** 2 - 2.0 * p3 * np.pi * tr**2)
    bank.setflags(write=False)
    return bank


def prefilter(gray_255: np.ndarray, fc: float = 4.0) -> np.ndarray:
    """``LMgist`` prefilt: log, whitening and local contrast normalisation (same shape out)."""
    w = 5
    s1 = fc / np.sqrt(np.log(2.0))
    img = np.log(np.asarray(gray_255, dtype=np.float64) + 1.0)
    img = np.pad(img, w, mode="symmetric")
    sn, sm = img.shape
    n = max(sn, sm)
    n = n + (n % 2)
    img = np.pad(img, ((0, n - sn), (0, n - sm)), mode="symmetric")
    fx, fy = np.meshgrid(np.arange(-n // 2, n // 2), np.arange(-n // 2, n // 2))
    gf = np.fft.fftshift(np.exp(-(fx**2.0 + fy**2.0) / (s1**2)))
    out = img - np.real(np.fft.ifft2(np.fft.fft2(img) * gf))
    localstd = np.sqrt(np.abs(np.fft.ifft2(np.fft.fft2(out**2) * gf)))
    out = out / (0.2 + localstd)
    return out[w : sn - w, w : sm - w]


def _block_means(x: np.ndarray, grid: int) -> np.ndarray:
    """Mean of ``x`` in each cell of a ``grid`` x ``grid`` tiling (``LMgist`` downN)."""
    ye = np.fix(np.linspace(0, x.shape[0], grid + 1)).astype(int)
    xe = np.fix(np.linspace(0, x.shape[1], grid + 1)).astype(int)
    out = np.empty((grid, grid))
    for i in range(grid):
        for j in range(grid):
            cell = x[ye[i] : ye[i + 1], xe[j] : xe[j + 1]]
            out[i, j] = cell.mean() if cell.size else 0.0
    return out


def gist(
    image: np.ndarray,
    *,
    grid: int = 8,
    orientations_per_scale: tuple[int, ...] = (8, 8, 8, 8),
    prefilter_fc: float = 4.0,
    boundary_extension: int = 32,
    grey: str = "mean",
    rescale: bool = True,
) -> np.ndarray:
    """GIST descriptor of an image.

    Parameters
    ----------
    image
        (H, W[, 3]) image (``uint8`` or float in [0, 1]); 200 x 200 in the paper.
    grid
        N of the N x N cell grid.
    orientations_per_scale
        Orientations of each scale (all equal for the (cell, scale, orientation) layout).
    prefilter_fc
        Cut-off of the whitening filter, cycles per image.
    boundary_extension
        Symmetric padding before the Gabor bank, pixels (0: circular boundary).
    grey, rescale
        Grey conversion and 0-255 rescale (:func:`gist_grey`; LMgist's by default).

    Returns
    -------
    numpy.ndarray
        (grid * grid, scales, orientations) float64; cells row-major.

    Examples
    --------
    >>> gist(np.zeros((64, 64, 3), np.uint8)).shape
    (64, 4, 8)
    """
    if len(set(orientations_per_scale)) != 1:
        raise ValueError("orientations_per_scale must be equal for every scale")
    img = prefilter(gist_grey(image, grey, rescale), prefilter_fc)
    b = int(boundary_extension)
    if b:
        img = np.pad(img, b, mode="symmetric")
    h, w = img.shape
    bank = gabor_bank(h, w, tuple(orientations_per_scale))
    import scipy.fft

    spec = scipy.fft.fft2(img)
    n_sc, n_or = len(orientations_per_scale), orientations_per_scale[0]
    energy = np.abs(scipy.fft.ifft2(spec[None] * bank, axes=(-2, -1), overwrite_x=True))
    if b:
        energy = energy[:, b : h - b, b : w - b]
    out = np.empty((grid * grid, n_sc, n_or))
    for k in range(bank.shape[0]):
        out[:, k // n_or, k % n_or] = _block_means(energy[k], grid).ravel()
    return out

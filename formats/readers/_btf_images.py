"""BTFs stored as one image per (light, view) direction pair, named by angles.

Shared by the UBO2003 (zip of JPEGs), ATRIUM (zip of Radiance HDR) and image
folder (UTIA convention) formats. A name carries the four angles in degrees
after the keys ``tl`` (light theta), ``pl`` (light phi), ``tv`` (view theta)
and ``pv`` (view phi), e.g. ``00008 tl000 pl000 tv030 pv030.jpg`` or
``tl015_pl060_tv000_pv000.png``; the angles are parsed by pattern, never by
fixed character offsets, and may carry decimals.

Lights and views are the distinct (theta, phi) pairs of the names, sorted by
theta then phi; every light must be present for every view (a tensor-product
sampling), exactly once. Images are decoded lazily, one dask task per view.
Image rows are stored top row first, so datasets read from images have
``image_origin = "top-left"``.

Integer images (8-bit JPEG/PNG, 16-bit PNG) are scaled to [0, 1] and, by
default, linearised with the sRGB transfer function (``linearize="srgb"``;
a number means ``value ** gamma``; ``None`` keeps the coded values).
Floating-point images (HDR, EXR) are linear already and are never clamped.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..color_models import LINEAR_RGB_NAMES
from ..errors import FormatError

if TYPE_CHECKING:
    import xarray as xr

KEYS = ("tl", "pl", "tv", "pv")
_PATTERNS = {k: re.compile(rf"(?<![a-z]){k}(-?\d+(?:\.\d+)?)", re.IGNORECASE) for k in KEYS}
INTEGER_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
FLOAT_EXTENSIONS = (".hdr", ".exr")

Linearize = str | float | None


def parse_angles(name: str, source: object) -> tuple[float, float, float, float] | None:
    """(tl, pl, tv, pv) in degrees from an image name, or ``None`` when it names no angles.

    A name with some keys but not all four, or a key twice, is an error.

    Examples
    --------
    >>> parse_angles("UBO2003/tv030_pv030/00008 tl000 pl000 tv030 pv030.jpg", "x.zip")
    (0.0, 0.0, 30.0, 30.0)
    """
    stem = os.path.splitext(os.path.basename(name))[0]
    found = {k: p.findall(stem) for k, p in _PATTERNS.items()}
    if not any(found.values()):
        return None
    bad = [k for k, v in found.items() if len(v) != 1]
    if bad:
        raise FormatError(
            f"{source}: image {name!r}: expected each of tl, pl, tv, pv once in the name, "
            f"found {', '.join(f'{k} x{len(found[k])}' for k in bad)}"
        )
    tl, pl, tv, pv = (float(found[k][0]) for k in KEYS)
    return tl, pl, tv, pv


@dataclass(frozen=True)
class ImageGrid:
    """Images of a BTF arranged by (light, view).

    Attributes
    ----------
    lights_deg, views_deg
        (n, 2) arrays of (theta, phi) in degrees, sorted.
    members
        ``members[v][l]`` is the name/path of the image of light l, view v.
    """

    lights_deg: np.ndarray
    views_deg: np.ndarray
    members: tuple[tuple[str, ...], ...]


def build_grid(names: Iterable[str], source: object, extensions: tuple[str, ...]) -> ImageGrid:
    """Arrange image names into a complete (light, view) grid, or explain what is missing."""
    table: dict[tuple[tuple[float, float], tuple[float, float]], str] = {}
    for name in names:
        if not name.lower().endswith(extensions):
            continue
        angles = parse_angles(name, source)
        if angles is None:
            continue
        key = ((angles[0], angles[1]), (angles[2], angles[3]))
        if key in table:
            raise FormatError(
                f"{source}: images {table[key]!r} and {name!r} both have tl pl tv pv = "
                f"{' '.join(f'{a:g}' for a in angles)}"
            )
        table[key] = name
    if not table:
        raise FormatError(
            f"{source}: no images named by angles (tl.. pl.. tv.. pv..) with extension "
            f"{', '.join(extensions)}"
        )
    lights = sorted({light for light, _ in table})
    views = sorted({view for _, view in table})
    missing = [(li, vi) for vi in views for li in lights if (li, vi) not in table]
    if missing:
        (tl, pl), (tv, pv) = missing[0]
        raise FormatError(
            f"{source}: {len(missing)} of {len(lights) * len(views)} (light, view) images are "
            f"missing, e.g. tl {tl:g} pl {pl:g} tv {tv:g} pv {pv:g}; a BTF needs every light "
            "direction for every view direction"
        )
    members = tuple(tuple(table[(li, vi)] for li in lights) for vi in views)
    return ImageGrid(np.array(lights, float), np.array(views, float), members)


# --------------------------------------------------------------------------- pixels


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1]."""
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB encoding (inverse of :func:`srgb_to_linear`)."""
    x = np.clip(x, 0.0, None)
    return np.where(x <= 0.0031308, x * 12.92, 1.055 * x ** (1 / 2.4) - 0.055)


def check_linearize(linearize: Linearize) -> Linearize:
    """Validate the ``linearize`` option (``"srgb"``, a positive gamma, or ``None``)."""
    if linearize in (None, "srgb", "none", False):
        return None if linearize in ("none", False) else linearize
    try:
        gamma = float(linearize)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise FormatError(
            f"linearize must be 'srgb', a gamma (e.g. 2.2) or None, got {linearize!r}"
        ) from None
    if not (math.isfinite(gamma) and gamma > 0):
        raise FormatError(f"linearize gamma must be positive, got {linearize!r}")
    return gamma


def _linear(x: np.ndarray, linearize: Linearize) -> np.ndarray:
    if linearize is None:
        return x
    if linearize == "srgb":
        return srgb_to_linear(x)
    return x ** float(linearize)  # type: ignore[arg-type]


def _coded(x: np.ndarray, linearize: Linearize) -> np.ndarray:
    if linearize is None:
        return x
    if linearize == "srgb":
        return linear_to_srgb(x)
    return np.clip(x, 0.0, None) ** (1.0 / float(linearize))  # type: ignore[arg-type]


def _channels_first(img: np.ndarray) -> np.ndarray:
    """(y, x[, c]) BGR(A) -> (c, y, x) RGB."""
    if img.ndim == 2:
        img = img[:, :, None]
    if img.shape[2] == 4:
        img = img[:, :, :3]
    if img.shape[2] == 3:
        img = img[:, :, ::-1]
    return np.ascontiguousarray(img.transpose(2, 0, 1))


def decode_image(data: bytes, name: str, source: object, linearize: Linearize) -> np.ndarray:
    """Decode JPEG/PNG/HDR bytes into (channel, y, x) float32 linear RGB."""
    import cv2

    buf = np.frombuffer(data, np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH) if buf.size else None
    if img is None:
        raise FormatError(f"{source}: image {name!r} cannot be decoded (damaged or not an image)")
    img = _channels_first(img)
    if img.dtype == np.uint8:
        return _linear(img.astype(np.float64) / 255.0, linearize).astype(np.float32)
    if img.dtype == np.uint16:
        return _linear(img.astype(np.float64) / 65535.0, linearize).astype(np.float32)
    return img.astype(np.float32)


def read_exr(path: str | os.PathLike) -> np.ndarray:
    """An OpenEXR file as (channel, y, x) float32 (RGB, or one grey channel)."""
    try:
        import OpenEXR
    except ImportError:
        raise FormatError(f"{path}: reading EXR needs the 'openexr' package") from None
    try:
        with OpenEXR.File(str(path)) as f:
            channels = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    except Exception as exc:  # OpenEXR raises plain RuntimeError/Exception
        raise FormatError(f"{path}: cannot be read as OpenEXR ({exc})") from None
    for key in ("RGB", "RGBA"):
        if key in channels:
            return np.ascontiguousarray(channels[key][..., :3].transpose(2, 0, 1), np.float32)
    if all(c in channels for c in "RGB"):
        return np.stack([channels[c] for c in "RGB"]).astype(np.float32)
    if len(channels) == 1:
        (only,) = channels.values()
        return only[None].astype(np.float32)
    raise FormatError(f"{path}: EXR channels {sorted(channels)}; expected RGB(A) or one channel")


def write_exr(path: str | os.PathLike, chw: np.ndarray) -> None:
    """Write (channel, y, x) float32 as a ZIP-compressed scanline EXR."""
    try:
        import OpenEXR
    except ImportError:
        raise FormatError(f"{path}: writing EXR needs the 'openexr' package") from None
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    pixels = np.ascontiguousarray(chw.transpose(1, 2, 0), np.float32)
    key = "RGB" if pixels.shape[2] == 3 else "Y"
    with OpenEXR.File(header, {key: pixels if key == "RGB" else pixels[..., 0]}) as f:
        f.write(str(path))


def encode_image(chw: np.ndarray, ext: str, linearize: Linearize, *, quality: int = 95) -> bytes:
    """Encode (channel, y, x) linear values as JPEG/PNG (8 or 16 bit) or Radiance HDR bytes."""
    import cv2

    img = chw.transpose(1, 2, 0)
    if img.shape[2] == 3:
        img = img[:, :, ::-1]
    if ext == ".hdr":
        ok, buf = cv2.imencode(ext, np.ascontiguousarray(img, np.float32))
    else:
        coded = np.clip(_coded(img.astype(np.float64), linearize), 0.0, 1.0)
        if ext == ".png":
            ok, buf = cv2.imencode(ext, np.round(coded * 65535).astype(np.uint16))
        else:
            params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
            ok, buf = cv2.imencode(ext, np.round(coded * 255).astype(np.uint8), params)
    if not ok:
        raise FormatError(f"OpenCV cannot encode {ext} images")
    return buf.tobytes()


# --------------------------------------------------------------------------- datasets


def grid_dataset(
    grid: ImageGrid,
    load_view: Callable[[tuple[str, ...]], np.ndarray],
    first: np.ndarray,
    attrs: Mapping[str, Any],
) -> xr.Dataset:
    """A lazy ``btf`` dataset from a grid; ``load_view(members) -> (light, channel, y, x)``."""
    import dask
    import dask.array as da

    from ..schemas import btf

    n_c, height, width = first.shape
    n_l = len(grid.lights_deg)
    views = [
        da.from_delayed(
            dask.delayed(load_view, pure=True)(members), (n_l, n_c, height, width), np.float32
        )
        for members in grid.members
    ]
    refl = da.stack(views, axis=1)  # (light, view, channel, y, x)
    channel = LINEAR_RGB_NAMES if n_c == 3 else tuple(f"C{i}" for i in range(n_c))
    return btf.from_numpy(
        refl,
        np.radians(grid.lights_deg[:, 0]),
        np.radians(grid.lights_deg[:, 1]),
        np.radians(grid.views_deg[:, 0]),
        np.radians(grid.views_deg[:, 1]),
        channel=channel,
        image_origin="top-left",
        **attrs,
    )


def check_shape(img: np.ndarray, first_shape: tuple[int, ...], name: str, source: object) -> None:
    """Every image of a BTF must have the first image's size and channel count."""
    if img.shape != first_shape:
        raise FormatError(
            f"{source}: image {name!r} is {img.shape[2]} x {img.shape[1]} with {img.shape[0]} "
            f"channels, expected {first_shape[2]} x {first_shape[1]} with {first_shape[0]} "
            "like the first image"
        )


def _degrees_text(value: float) -> str:
    if abs(value - round(value)) < 1e-6:
        return f"{round(value):03d}"
    return f"{value:07.3f}"


def image_name(pattern: str, theta_l: float, phi_l: float, theta_v: float, phi_v: float) -> str:
    """A file name from ``pattern`` with ``{tl} {pl} {tv} {pv}`` (radians in, degrees out)."""
    deg = [math.degrees(theta_l), math.degrees(phi_l) % 360.0]
    deg += [math.degrees(theta_v), math.degrees(phi_v) % 360.0]
    deg = [0.0 if abs(d - 360.0) < 1e-9 else d for d in deg]
    return pattern.format(**{k: _degrees_text(d) for k, d in zip(KEYS, deg, strict=True)})


def iter_images(ds: Any, pattern: str) -> Iterable[tuple[str, np.ndarray]]:
    """(name, (channel, y, x) float32) per (light, view) of a ``btf`` dataset, top row first."""
    if ds.attrs.get("cgstore_kind") != "btf":
        raise FormatError(
            f"image-based BTF formats hold a 'btf' dataset, got {ds.attrs.get('cgstore_kind')!r}"
        )
    if ds.attrs.get("color_space") not in ("linear_rgb", "spectral"):
        raise FormatError(
            f"images hold linear values; this BTF is in {ds.attrs.get('color_space')!r} "
            "(decode it first)"
        )
    flip = ds.attrs.get("image_origin") == "bottom-left"
    lt, lp = ds["light_theta"].values, ds["light_phi"].values
    vt, vp = ds["view_theta"].values, ds["view_phi"].values
    refl = ds["reflectance"].variable
    for v in range(len(vt)):
        block = np.asarray(refl[:, v], np.float32)  # (light, channel, y, x)
        for li in range(len(lt)):
            img = block[li, :, ::-1] if flip else block[li]
            yield image_name(pattern, lt[li], lp[li], vt[v], vp[v]), img


def single_dataset(datasets: Mapping[str, Any], path: Path) -> xr.Dataset:
    """The one dataset a single-BTF container holds."""
    if len(datasets) != 1:
        raise FormatError(
            f"{path}: holds one BTF; got {len(datasets)} datasets ({', '.join(datasets)})"
        )
    return next(iter(datasets.values()))

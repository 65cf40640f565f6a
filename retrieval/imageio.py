"""Reading, checksumming and resizing images for the retrieval pipeline.

Every descriptor is computed on a square RGB ``uint8`` image of side
``image_size`` (200 px in de Melo et al., section 4.2). Greyscale files are
expanded to R=G=B, alpha is dropped, and the EXIF ``Orientation`` tag (a phone
photo stored sideways) is applied, as every viewer does, so a rotated, tagged
copy of an indexed photo describes like the photo. :func:`structure_problem`
names images with nothing to describe (constant, all black, a few pixels).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
from cgstore.formats.errors import FormatError

#: File extensions the index builder picks up when given a folder.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")


def sha256_file(path: str | os.PathLike, *, block_bytes: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file's bytes.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "a.bin"
    >>> _ = p.write_bytes(b"abc")
    >>> sha256_file(p)[:16]
    'ba7816bf8f01cfea'
    """
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(block_bytes):
            h.update(chunk)
    return h.hexdigest()


def as_rgb_uint8(image: np.ndarray) -> np.ndarray:
    """An (H, W, 3) ``uint8`` RGB copy of a grey, RGB or RGBA array (floats in [0, 1])."""
    arr = np.asarray(image)
    if arr.dtype.kind == "f":
        arr = np.clip(np.nan_to_num(arr) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    elif arr.dtype != np.uint8:
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    elif arr.ndim == 3 and arr.shape[2] == 1:
        arr = np.repeat(arr, 3, axis=2)
    elif arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[:, :, :3]
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise FormatError(f"expected an image of shape (H, W[, 1|3|4]), got {np.shape(image)}")
    return np.ascontiguousarray(arr)


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) ``uint8`` RGB.

    Raises
    ------
    FormatError
        The file is missing, empty, or not an image OpenCV can decode.
    """
    import cv2

    path = Path(path)
    try:
        raw = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if raw.size == 0:
        raise FormatError(f"{path}: empty file, expected an image")
    img = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FormatError(f"{path}: not a decodable image (OpenCV cannot read it)")
    if img.dtype == np.uint16:
        img = (img // 257).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 3:
        img = img[:, :, ::-1]
    elif img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, [2, 1, 0]]
    return as_rgb_uint8(apply_orientation(img, exif_orientation(path)))


def exif_orientation(path: str | os.PathLike) -> int:
    """The EXIF ``Orientation`` tag (1-8) of an image file; 1 when absent or unreadable.

    Only the header is parsed (Pillow), the pixels are not decoded.
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            value = int(im.getexif().get(0x0112, 1))
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError):
        return 1
    return value if 1 <= value <= 8 else 1


def apply_orientation(image: np.ndarray, orientation: int) -> np.ndarray:
    """Turn a decoded (H, W[, C]) array upright for EXIF ``Orientation`` 1-8.

    Same results as ``PIL.ImageOps.exif_transpose`` (tested for all eight).

    Examples
    --------
    >>> a = np.arange(6).reshape(2, 3)
    >>> apply_orientation(a, 6).tolist()  # stored rotated 90 deg counter-clockwise
    [[3, 0], [4, 1], [5, 2]]
    """
    a = np.asarray(image)
    ops = {
        1: lambda x: x,
        2: lambda x: x[:, ::-1],
        3: lambda x: x[::-1, ::-1],
        4: lambda x: x[::-1],
        5: lambda x: x.swapaxes(0, 1),
        6: lambda x: np.rot90(x, -1),
        7: lambda x: np.rot90(x, 2).swapaxes(0, 1),
        8: lambda x: np.rot90(x, 1),
    }
    return np.ascontiguousarray(ops.get(int(orientation), ops[1])(a))


#: Images with a side below this many pixels have no structure to describe (one HOG cell).
MIN_SIDE_PX = 8


def structure_problem(image: np.ndarray) -> str:
    """Why an image has nothing to describe, or ``""`` when it has structure.

    ``"constant"``: every pixel equal (all black, all white, a flat colour):
    every descriptor is the same for all such images, so they tie and rank
    arbitrarily. ``"tiny"``: a side below :data:`MIN_SIDE_PX` pixels (a 1 x 1
    image is a constant image resized).

    Examples
    --------
    >>> structure_problem(np.zeros((50, 60, 3), np.uint8))
    'constant'
    >>> structure_problem(np.zeros((1, 1, 3), np.uint8))
    'tiny'
    >>> structure_problem(np.eye(20, dtype=np.uint8) * 255)
    ''
    """
    a = np.asarray(image)
    if a.shape[0] < MIN_SIDE_PX or a.shape[1] < MIN_SIDE_PX:
        return "tiny"
    if a.size == 0 or a.min() == a.max():
        return "constant"
    return ""


def resize_square(image: np.ndarray, size: int = 200) -> np.ndarray:
    """Resize to ``size`` x ``size`` (area interpolation when shrinking, cubic when growing)."""
    import cv2

    img = as_rgb_uint8(image)
    if img.shape[:2] == (size, size):
        return img
    interp = cv2.INTER_AREA if min(img.shape[:2]) >= size else cv2.INTER_CUBIC
    return cv2.resize(img, (size, size), interpolation=interp)


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) float64 luminance in [0, 1] (ITU-R 601 weights) of an RGB image."""
    img = as_rgb_uint8(image).astype(np.float64) / 255.0
    return img @ np.array([0.299, 0.587, 0.114])

"""Reading, checksumming and resizing images for the retrieval pipeline.

Every descriptor is computed on a square RGB ``uint8`` image of side
``image_size`` (200 px in de Melo et al., section 4.2). Greyscale files are
expanded to R=G=B, alpha is dropped.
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
    return as_rgb_uint8(img)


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

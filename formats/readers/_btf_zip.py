"""Zip archives of angle-named BTF images (UBO2003 JPEGs, ATRIUM Radiance HDR).

Each dask task reopens the archive by path (so workers never share a handle)
and decodes the images of one view.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DamagedFileError, FormatError, RefusedContentError
from ._btf_images import (
    Linearize,
    build_grid,
    check_linearize,
    check_shape,
    decode_image,
    encode_image,
    grid_dataset,
    iter_images,
    single_dataset,
)

ZIP_MAGIC = b"PK\x03\x04"


def _open(path: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise FormatError(f"{path}: not a readable zip archive ({exc})") from None


#: Largest first member inflated before the image size is known [bytes].
FIRST_MEMBER_MAX_BYTES = 256 << 20


def member_limit(image_shape: tuple[int, ...]) -> int:
    """Most bytes an encoded image of ``image_shape`` (channels, y, x) may inflate to.

    An 8-bit JPEG or an RGBE Radiance file is never larger than twice its
    float32 pixels, plus headers.
    """
    return 2 * 4 * int(np.prod(image_shape)) + (64 << 10)


def _member(z: zipfile.ZipFile, name: str, path: object, limit: int) -> bytes:
    """The bytes of member ``name``, inflating at most ``limit`` bytes.

    A member that declares (or turns out to expand to) more than ``limit``
    bytes is refused before (or while) it is decompressed: a zip bomb cannot
    drive memory beyond the limit.
    """
    try:
        info = z.getinfo(name)
        if info.file_size > limit:
            raise RefusedContentError(
                f"{path}: member {name!r} declares {info.file_size} bytes uncompressed, more than "
                f"the {limit} bytes an image of this BTF can take; refusing to inflate it "
                "(a zip bomb or a damaged archive)"
            )
        with z.open(info) as fh:
            data = fh.read(limit + 1)
    except (zipfile.BadZipFile, OSError, KeyError, EOFError, zlib.error) as exc:
        raise DamagedFileError(f"{path}: member {name!r} cannot be read ({exc})") from None
    if len(data) > limit:
        raise RefusedContentError(
            f"{path}: member {name!r} expands beyond {limit} bytes (it declares "
            f"{info.file_size}); refusing to inflate it (a zip bomb or a damaged archive)"
        )
    return data


def _check_declared_sizes(z: zipfile.ZipFile, members: Any, path: object, limit: int) -> None:
    """Refuse the archive if any image member declares more than ``limit`` bytes."""
    for view in members:
        for name in view:
            size = z.getinfo(name).file_size
            if size > limit:
                raise RefusedContentError(
                    f"{path}: member {name!r} declares {size} bytes uncompressed, more than the "
                    f"{limit} bytes an image of this BTF can take; refusing to inflate it "
                    "(a zip bomb or a damaged archive)"
                )


def _load_view(
    path: str, members: tuple[str, ...], linearize: Linearize, shape: tuple[int, ...]
) -> np.ndarray:
    out = np.empty((len(members), *shape), np.float32)
    limit = member_limit(shape)
    with _open(Path(path)) as z:
        for i, name in enumerate(members):
            img = decode_image(_member(z, name, path, limit), name, path, linearize)
            check_shape(img, shape, name, path)
            out[i] = img
    return out


def read_zip(
    path: Path,
    extensions: tuple[str, ...],
    *,
    linearize: Linearize,
    reader: str,
    sampling: str,
    group: str | None,
) -> dict[str, Any]:
    """A zip of angle-named images as ``{group: btf dataset}`` (lazy).

    ``sampling`` names the device; the direction counts are appended.
    """
    linearize = check_linearize(linearize)
    with _open(path) as z:
        grid = build_grid(z.namelist(), path, extensions)
        first_name = grid.members[0][0]
        data = _member(z, first_name, path, FIRST_MEMBER_MAX_BYTES)
        first = decode_image(data, first_name, path, linearize)
        _check_declared_sizes(z, grid.members, path, member_limit(first.shape))

    def load(members: tuple[str, ...]) -> np.ndarray:
        return _load_view(str(path), members, linearize, first.shape)

    n_l, n_v = len(grid.lights_deg), len(grid.views_deg)
    name = f"{sampling} ({n_l})" if n_l == n_v else f"{sampling} ({n_l} lights x {n_v} views)"
    attrs = {"sampling": name, "source_file": str(path), "reader": reader}
    if linearize is not None:
        attrs["linearized_from"] = str(linearize)
    ds = grid_dataset(grid, load, first, attrs)
    return {group or f"btf/{path.stem}": ds}


def write_zip(
    path: Path,
    datasets: Any,
    *,
    overwrite: bool,
    pattern: str,
    ext: str,
    linearize: Linearize,
    quality: int = 95,
) -> None:
    """Write one ``btf`` dataset as a zip of angle-named images, atomically."""
    from ..store import atomic_file

    ds = single_dataset(datasets, path)
    linearize = check_linearize(linearize)
    with (
        atomic_file(path, overwrite=overwrite) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as z,
    ):
        for name, img in iter_images(ds, pattern):
            z.writestr(name, encode_image(img, ext, linearize, quality=quality))


def sniff_zip(path: Path, extensions: tuple[str, ...]) -> bool:
    """Whether a zip holds angle-named images with one of ``extensions``."""
    from ._btf_images import parse_angles

    with zipfile.ZipFile(path) as z:
        for name in z.namelist()[:200]:
            if name.lower().endswith(extensions):
                try:
                    if parse_angles(name, path) is not None:
                        return True
                except FormatError:
                    continue
    return False

"""A folder of BTF images named ``tl{..}_pl{..}_tv{..}_pv{..}`` (UTIA convention).

Images may be PNG (8 or 16 bit), JPEG, EXR (via the ``openexr`` package) or
Radiance HDR, anywhere below the folder; angles are in degrees in the names
and parsed by pattern. Integer images are scaled to [0, 1] and linearised
with the sRGB curve by default (``linearize``); EXR/HDR are linear HDR and
kept as they are. The writer stores 16-bit PNG (default), EXR or HDR into a
new folder, atomically (a temporary folder renamed into place).

Examples
--------
>>> from cgstore.formats import registry
>>> registry.get("btf_images").options
('linearize', 'group', 'ext')
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError, StoreError
from ..registry import FileFormat, register
from ._btf_images import (
    FLOAT_EXTENSIONS,
    INTEGER_EXTENSIONS,
    Linearize,
    build_grid,
    check_linearize,
    check_shape,
    decode_image,
    encode_image,
    grid_dataset,
    iter_images,
    parse_angles,
    read_exr,
    single_dataset,
    write_exr,
)

EXTENSIONS = INTEGER_EXTENSIONS + FLOAT_EXTENSIONS
PATTERN = "tl{tl}_pl{pl}_tv{tv}_pv{pv}"


def _read_one(root: Path, name: str, linearize: Linearize) -> np.ndarray:
    path = root / name
    if name.lower().endswith(".exr"):
        return read_exr(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({exc.strerror})") from None
    return decode_image(data, name, root, linearize)


def _load_view(
    root: str, members: tuple[str, ...], linearize: Linearize, shape: tuple[int, ...]
) -> np.ndarray:
    out = np.empty((len(members), *shape), np.float32)
    for i, name in enumerate(members):
        img = _read_one(Path(root), name, linearize)
        check_shape(img, shape, name, root)
        out[i] = img
    return out


def _names(root: Path) -> list[str]:
    return sorted(
        str(p.relative_to(root)) for p in root.rglob("*") if p.suffix.lower() in EXTENSIONS
    )


def read_image_folder(
    path: Path, *, linearize: Linearize = "srgb", group: str | None = None, **_: Any
) -> dict[str, Any]:
    """Read a folder of angle-named images into ``{group: btf dataset}`` (lazy)."""
    root = Path(path)
    if not root.is_dir():
        raise FormatError(f"{root}: expected a folder of tl.._pl.._tv.._pv.. images")
    linearize = check_linearize(linearize)
    grid = build_grid(_names(root), root, EXTENSIONS)
    first = _read_one(root, grid.members[0][0], linearize)

    def load(members: tuple[str, ...]) -> np.ndarray:
        return _load_view(str(root), members, linearize, first.shape)

    attrs = {"sampling": "image folder", "source_file": str(root), "reader": "btf_images"}
    if linearize is not None and not grid.members[0][0].lower().endswith(FLOAT_EXTENSIONS):
        attrs["linearized_from"] = str(linearize)
    return {group or f"btf/{root.name}": grid_dataset(grid, load, first, attrs)}


@contextlib.contextmanager
def _atomic_folder(path: Path, overwrite: bool):
    if path.exists() and not overwrite:
        raise StoreError(f"{path}: already exists; pass --force (overwrite=True) to replace it")
    if path.exists() and not path.is_dir():
        raise StoreError(f"{path}: exists and is not a folder")
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.mkdir(parents=False)
    try:
        yield tmp
        if path.exists():
            trash = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.old")
            os.replace(path, trash)
            os.replace(tmp, path)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_image_folder(
    path: Path,
    datasets: Any,
    *,
    overwrite: bool = False,
    ext: str = ".png",
    linearize: Linearize = "srgb",
    **_: Any,
) -> None:
    """Write a ``btf`` as a folder of images (``.png`` 16 bit, ``.exr`` or ``.hdr``)."""
    ds = single_dataset(datasets, Path(path))
    ext = ext if ext.startswith(".") else "." + ext
    if ext not in (".png", ".exr", ".hdr"):
        raise FormatError(f"ext must be .png, .exr or .hdr, got {ext!r}")
    linearize = check_linearize(linearize)
    with _atomic_folder(Path(path), overwrite) as tmp:
        for name, img in iter_images(ds, PATTERN + ext):
            if ext == ".exr":
                write_exr(tmp / name, img)
            else:
                (tmp / name).write_bytes(encode_image(img, ext, linearize))


def _sniff(path: Path, head: bytes) -> bool:
    if not path.is_dir():
        return False
    for p in path.rglob("*"):
        if p.suffix.lower() in EXTENSIONS:
            with contextlib.suppress(FormatError):
                if parse_angles(p.name, path) is not None:
                    return True
    return False


FORMAT = register(
    FileFormat(
        name="btf_images",
        description="folder of BTF images named tl.._pl.._tv.._pv.. (PNG/EXR/HDR, UTIA)",
        extensions=(),
        read=read_image_folder,
        write=write_image_folder,
        sniff=_sniff,
        options=("linearize", "group", "ext"),
    )
)

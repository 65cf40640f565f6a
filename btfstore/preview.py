"""Preview images of stored BTFs: a grid of (light, view) images and one texel's ABRDF.

Works on ``btf`` datasets (reads only the requested images and the texel's
column) and on ``btf_factors`` (decodes only those, through
:func:`formats.btf_decode.decode_factors`). HDR values are tone-mapped for
display with Reinhard's ``x / (1 + x)`` at an exposure and a 2.2 gamma.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from cgstore.formats.errors import ParameterError, where


def tone_map(rgb: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """Linear HDR -> display values in [0, 1] (Reinhard, then gamma 2.2).

    Examples
    --------
    >>> tone_map(np.array([0.0, 1.0, 1e6])).round(3).tolist()
    [0.0, 0.73, 1.0]
    """
    x = np.clip(np.asarray(rgb, dtype=np.float64) * exposure, 0.0, None)
    return (x / (1.0 + x)) ** (1 / 2.2)


def _kind(path: Any, group: str) -> tuple[str, dict[str, Any]]:
    from cgstore.formats.store import open_h5

    with open_h5(path) as f:
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f[group].attrs.items()}
    return str(attrs.get("cgstore_kind")), attrs


def read_images(path: str | os.PathLike, group: str, pairs: list[tuple[int, int]]) -> np.ndarray:
    """Linear images (pair, y, x, channel) of the (light, view) index pairs."""
    from cgstore.formats.btf_decode import decode_factors, model_of
    from cgstore.formats.store import open_h5, resolve_group

    group = resolve_group(path, group)
    kind, attrs = _kind(path, group)
    images = []
    for li, vi in pairs:
        if kind == "btf_factors":
            img = decode_factors(path, group, lights=[li], views=[vi], dtype=np.float64)[0, 0]
        elif kind == "btf":
            with open_h5(path) as f:
                img = np.asarray(f[group]["reflectance"][li, vi], dtype=np.float64)
            if attrs.get("color_space") != "linear_rgb":
                img = model_of(attrs, path, group).decode(img, axis=0)
        else:
            raise ParameterError(f"{where(path, group)}: cannot preview a {kind!r} dataset")
        images.append(np.moveaxis(img, 0, -1))
    return np.stack(images)


def read_abrdf(path: str | os.PathLike, group: str, y: int, x: int) -> np.ndarray:
    """Linear ABRDF (light, view, channel) of texel (y, x)."""
    from cgstore.formats.btf_decode import decode_factors, model_of
    from cgstore.formats.store import open_h5, resolve_group

    group = resolve_group(path, group)
    kind, attrs = _kind(path, group)
    if kind == "btf_factors":
        return decode_factors(path, group, region=(x, y, 1, 1), dtype=np.float64)[..., 0, 0]
    if kind != "btf":
        raise ParameterError(f"{where(path, group)}: cannot preview a {kind!r} dataset")
    with open_h5(path) as f:
        dset = f[group]["reflectance"]
        if not (0 <= y < dset.shape[3] and 0 <= x < dset.shape[4]):
            raise ParameterError(
                f"{where(path, group, 'reflectance')}: texel ({y}, {x}) outside "
                f"{dset.shape[3]} x {dset.shape[4]}"
            )
        abrdf = np.asarray(dset[:, :, :, y, x], dtype=np.float64)
    if attrs.get("color_space") != "linear_rgb":
        abrdf = model_of(attrs, path, group).decode(abrdf, axis=2)
    return abrdf


def write_preview(
    path: str | os.PathLike,
    group: str | None,
    png: str | os.PathLike,
    *,
    pairs: list[tuple[int, int]] | None = None,
    texel: tuple[int, int] = (0, 0),
    exposure: float = 1.0,
    overwrite: bool = False,
) -> None:
    """Write a PNG: one tile per (light, view) pair, and the ABRDF of ``texel`` (light x view).

    Parameters
    ----------
    path, group
        Store and a ``btf`` or ``btf_factors`` group.
    png
        Output file (written atomically).
    pairs
        (light, view) index pairs; default: light 0 with views 0, n/3, 2n/3.
    texel
        (y, x) whose ABRDF is shown.
    exposure
        Multiplier before tone mapping.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cgstore.formats.store import atomic_file, open_h5, resolve_group

    group = resolve_group(path, group)
    with open_h5(path) as f:
        nv = f[group]["view_theta"].shape[0]
    pairs = pairs or [(0, 0), (0, nv // 3), (0, 2 * nv // 3)]
    images = read_images(path, group, pairs)
    abrdf = read_abrdf(path, group, *texel)
    n = len(pairs) + 1
    fig, axes = plt.subplots(1, n, figsize=(3 * n, 3.2))
    for ax, img, (li, vi) in zip(axes[:-1], images, pairs, strict=True):
        ax.imshow(tone_map(img[..., :3], exposure), interpolation="nearest")
        ax.set_title(f"light {li}, view {vi}", fontsize=9)
        ax.axis("off")
    axes[-1].imshow(tone_map(abrdf[..., :3], exposure), interpolation="nearest", aspect="auto")
    axes[-1].set_title(f"ABRDF of texel {texel}", fontsize=9)
    axes[-1].set_xlabel("view")
    axes[-1].set_ylabel("light")
    fig.tight_layout()
    with atomic_file(png, overwrite=overwrite) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)

"""Inputs of BTF enlargement (Steinhausen et al., sec. 3.2): S, its SVD, constraint images C, C_S.

From a stored, spatially complete ``btf`` dataset M (linear RGB) the method
takes

- the full measurement ``S`` of a small *sample region* (cropped from M,
  streamed into a store of its own) and its truncated SVD in the paper's
  logarithmic range reduction (``yuv_log``: log Y, U/Y, V/Y), all channels in
  one factorisation (rows stack (light, view, channel)):
  ``S ~ U_S Sigma_S V_S^T`` (Eq. 8), exemplar ``Z = Sigma_S V_S^T`` (Eq. 9);
- a constraint set ``C`` of images of the whole *target region*, coded the
  same way: ``"top"`` (top light, top view), ``"random10"`` (top plus nine
  random (light, view) pairs) or ``"mean"`` (the mean colour image of Eq. 10:
  the top view averaged over every light, in linear RGB, then coded);
- ``C_S``, the same images cropped to the sample region, and the constraint
  matrix ``A`` (rows of ``U_S`` for the constraint images; for the mean
  image, the mean of the top-view rows over the lights) so that
  ``A z ~ c`` for a texel's component vector ``z``.

The mean image is averaged in linear RGB (as a photograph under diffuse light
would be) while ``A`` averages log-coded rows; by Jensen's inequality the two
differ, a possible cause of the colour shift the paper reports for this
constraint.

Regions are ``(x0, y0, w, h)`` in texels, as on the command line.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cgstore.formats.errors import ParameterError, SchemaError, where
from cgstore.formats.progress import Progress, notify

from .constraints import (  # noqa: F401 (re-exported)
    CONSTRAINT_KINDS,
    ConstraintSet,
    constraint_pairs,
    read_constraint_images,
    top_index,
)
from .regions import Region, btf_extent, check_region, parse_region  # noqa: F401


@dataclass
class SampleSVD:
    """Truncated SVD of the sample region in coded space (Eq. 8).

    Attributes
    ----------
    U
        (rows, k) eigen-ABRDFs, rows stacking (light, view, channel).
    S
        (k,) singular values.
    V
        (k, h, w) eigen-textures (unit rows).
    color_model
        Configuration of the range reduction (``yuv_log``).
    """

    U: np.ndarray
    S: np.ndarray
    V: np.ndarray
    color_model: dict[str, Any]

    @property
    def Z(self) -> np.ndarray:
        """Exemplar ``Sigma_S V_S^T`` (k, h, w) (Eq. 9)."""
        return self.S[:, None, None] * self.V


@dataclass
class EnlargementInputs:
    """Everything Algorithm 1 needs, plus where it came from."""

    sample: SampleSVD
    constraints: ConstraintSet
    A: np.ndarray
    sample_region: Region
    target_region: Region
    n_light: int
    n_view: int
    n_channel: int
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def Z(self) -> np.ndarray:
        return self.sample.Z


def crop_btf(
    path: str | os.PathLike,
    group: str | None,
    region: Region | str,
    out_path: str | os.PathLike,
    out_group: str = "btf/sample",
    *,
    overwrite: bool = False,
    max_block_bytes: int = 64 * 2**20,
    compression: str = "gzip:1",
) -> str:
    """Stream the texels of ``region`` of a stored BTF into a new linear-RGB ``btf`` store.

    The source is a ``btf`` (any colour space) or a ``btf_factors`` store
    (:class:`.source.BTFSource`); a factor store is decoded region by region
    (only the rows of the region, every direction), never whole. Reads and
    writes block by block (texel rows of the region, or tiles of one row where a
    row of every direction exceeds the budget; at most about ``max_block_bytes``
    each), so memory is bounded by a block, not by the BTF.
    ``compression`` (see :mod:`formats.compression`): the pipelines' own work
    crops, read several times by the out-of-core SVD, use ``"none"``; HDR
    float32 gains only ~30 % from gzip and decompressing costs more than
    reading the larger file.

    Returns
    -------
    str
        The group written.
    """
    import dask
    import dask.array as da
    from cgstore.formats import store
    from cgstore.formats.schemas import btf

    from .source import BTFSource

    region = parse_region(region)
    src = BTFSource.open(path, group)
    check_region(region, src.height, src.width, "region", src.location)
    nl, nv, nc = src.n_light, src.n_view, src.n_channel
    rows = src.rows_per_block(nl * nv, region.w, max_block_bytes)
    # a texel row of all directions larger than the budget (e.g. Dome I, 22801 directions):
    # tiles of fewer columns
    cols = region.w if rows > 1 else min(region.w, src.rows_per_block(nl * nv, 1, max_block_bytes))
    parts = []
    for a in range(region.y0, region.y0 + region.h, rows):
        b = min(a + rows, region.y0 + region.h)
        tiles = []
        for c in range(region.x0, region.x0 + region.w, cols):
            d = min(c + cols, region.x0 + region.w)
            block = dask.delayed(src.read)(slice(a, b), slice(c, d))
            tiles.append(
                da.from_delayed(block, (nl, nv, nc, b - a, d - c), np.float64).astype(np.float32)
            )
        parts.append(da.concatenate(tiles, axis=4))
    data = da.concatenate(parts, axis=3)
    keep = ("sampling", "device", "image_origin")
    attrs = {k: src.attrs[k] for k in keep if k in src.attrs}
    crop = btf.from_numpy(
        data,
        *src.angles,
        channel=src.channel,
        color_space="linear_rgb",
        source_file=f"{src.path}:{src.group} region {region.as_text()}",
        reader="cgstore.btfstore.enlarge.inputs.crop_btf",
        **attrs,
    )
    store.write_dataset(
        out_path,
        out_group,
        crop,
        if_exists="replace_group" if overwrite else "fail",
        chunks={"light": nl, "view": nv, "y": 1, "x": min(16, region.w)},
        compression=compression,
    )
    return "/" + out_group.strip("/")


#: Sample matrices up to this size are factorised in memory by ``svd_method="auto"``.
IN_MEMORY_SVD_BYTES = 256 * 2**20


def sample_svd(
    crop_path: str | os.PathLike,
    group: str,
    rank: int,
    *,
    method: str = "auto",
    color_model: str = "yuv_log",
    **options: Any,
) -> SampleSVD:
    """Truncated SVD (Eq. 8) of a stored sample ``btf``, all coded channels in one matrix.

    Parameters
    ----------
    crop_path, group
        The stored sample (linear RGB).
    rank
        Components k, capped at ``min(rows, texels)``.
    method
        ``"numpy"``: read the matrix and use :func:`numpy.linalg.svd`;
        ``"empca"`` / ``"merge"``: out of core through
        :func:`btfstore.factorize.compress.compress_btf` (``layout="fmf"``), whose
        factors are kept in ``<crop_path>.svd.h5`` (group ``btf_factors/sample``);
        ``"auto"``: numpy up to :data:`IN_MEMORY_SVD_BYTES`, else eigenspace
        merging (one pass over the data).
    color_model
        Range reduction (the paper's ``yuv_log``).
    """
    from cgstore.btfstore.factorize.compress import compress_btf
    from cgstore.btfstore.factorize.matrix import BTFMatrix
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.store import open_h5

    config = get_color_model(color_model).config()
    matrix = BTFMatrix(os.fspath(crop_path), group, color_model=config)
    n, m = matrix.shape
    if method == "auto":
        method = "numpy" if 8 * n * m <= IN_MEMORY_SVD_BYTES else "merge"
    if method == "numpy":
        _, _, ny, nx = matrix.shape5[1:]
        B = matrix.read(0, ny)
        U, S, Vt = np.linalg.svd(B, full_matrices=False)
        k = int(min(rank, S.size))
        return SampleSVD(U[:, :k], S[:k], Vt[:k].reshape(k, ny, nx), config)
    if method not in ("empca", "merge"):
        raise ParameterError(f"unknown SVD method {method!r}; use auto, numpy, empca or merge")
    # the factors go to a small store beside the crop: an atomic update of the
    # crop itself would copy the whole (multi-GB) file first
    factors_path = os.fspath(crop_path) + ".svd.h5"
    if os.path.exists(factors_path):
        os.remove(factors_path)
    report = compress_btf(
        crop_path,
        group,
        factors_path,
        "btf_factors/sample",
        ranks=(int(rank),),
        method=method,
        layout="fmf",
        color_model=config,
        overwrite=True,
        factor_dtype="float64",
        **options,
    )
    with open_h5(factors_path) as f:
        g = f[report.group]
        k = int(g["rank"][0])
        U = np.asarray(g["U"][0, :, :k], np.float64)
        S = np.asarray(g["S"][0, :k], np.float64)
        V = np.asarray(g["V"][0, :k], np.float64)
        if "mean" in g:
            raise SchemaError(f"{where(factors_path, report.group)}: expected an uncentred SVD")
    return SampleSVD(U, S, V, dict(report.color_model or {"name": "rgb"}))


def prepare_inputs(
    path: str | os.PathLike,
    group: str | None,
    sample_region: Region | str,
    *,
    constraints: str = "top",
    target_region: Region | str | None = None,
    rank: int = 64,
    work_dir: str | os.PathLike,
    n_random: int = 9,
    seed: int = 0,
    svd_method: str = "auto",
    sample: SampleSVD | None = None,
    mean_colour: str = "average",
    progress: Progress | None = None,
) -> EnlargementInputs:
    """Build the inputs of Algorithm 1 from a stored, spatially complete ``btf``.

    Parameters
    ----------
    path, group
        The full measurement M (linear RGB).
    sample_region
        ``x0,y0,w,h`` of the completely measured region S.
    constraints
        ``"top"``, ``"random10"`` or ``"mean"``.
    target_region
        ``x0,y0,w,h`` of the region to reconstruct (the area the constraint
        photographs cover); default the whole stored BTF.
    rank
        Components k of the sample SVD.
    work_dir
        Folder for the cropped sample store (``sample.h5``).
    n_random, seed
        Random pairs besides the top one for ``"random10"``, and their seed.
    svd_method
        ``"auto"``, ``"numpy"``, ``"empca"`` or ``"merge"`` (see :func:`sample_svd`).
    sample
        A precomputed SVD of the same sample region (e.g. shared by runs with
        different constraint sets); ``rank`` and ``svd_method`` are then unused.
    mean_colour
        How the ``"mean"`` constraint image is formed
        (:data:`btfstore.enlarge.constraints.MEAN_COLOUR_DEFINITIONS`).
    progress
        Optional ``progress(message)`` before each step.

    Raises
    ------
    ParameterError
        A region lies outside the stored BTF, or the constraint set is unknown.
    """
    from .source import BTFSource

    src = BTFSource.open(path, group)
    group, height, width = src.group, src.height, src.width
    sample_region = parse_region(sample_region)
    target = Region(0, 0, width, height) if target_region is None else parse_region(target_region)
    loc = src.location
    check_region(target, height, width, "target region", loc)
    check_region(sample_region, height, width, "sample region", loc)
    lt, vt = src.angles[0], src.angles[2]
    nl, nv, nc = src.n_light, src.n_view, src.n_channel
    pairs = constraint_pairs(constraints, lt, vt, n_random=n_random, seed=seed)

    def say(message: str) -> None:
        notify(progress, message)

    if sample is None:
        crop_path = os.path.join(os.fspath(work_dir), "sample.h5")
        say(f"cropping the sample region {sample_region.as_text()}")
        crop_group = crop_btf(
            path, group, sample_region, crop_path, overwrite=True, compression="none"
        )
        say(f"rank-{rank} SVD of the sample ({svd_method})")
        sample = sample_svd(crop_path, crop_group, rank, method=svd_method)
    elif sample.V.shape[1:] != (sample_region.h, sample_region.w):
        raise ParameterError(
            f"{loc}: the given sample SVD is {sample.V.shape[1]} x {sample.V.shape[2]} texels, "
            f"the sample region {sample_region.h} x {sample_region.w}"
        )
    say(f"reading {len(pairs)} constraint image(s) ({constraints})")
    images, sample_images = read_constraint_images(
        path, group, pairs, [target, sample_region], sample.color_model, mean_colour=mean_colour
    )
    weights = np.zeros((len(pairs), nl * nv))
    for i, (li, vi) in enumerate(pairs):
        if li < 0:
            weights[i, np.arange(nl) * nv + vi] = 1.0 / nl
        else:
            weights[i, li * nv + vi] = 1.0
    cset = ConstraintSet(constraints, pairs, weights, images, sample_images)
    return EnlargementInputs(
        sample=sample,
        constraints=cset,
        A=cset.matrix(sample.U, nc),
        sample_region=sample_region,
        target_region=target,
        n_light=nl,
        n_view=nv,
        n_channel=nc,
        source={
            "file": os.fspath(path),
            "group": group,
            "pairs": json.dumps(pairs),
            "mean_colour": mean_colour,
        },
    )

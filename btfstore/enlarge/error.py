"""Average ABRDF RMSE (Steinhausen et al., Eq. 11) of an enlargement, streamed over the reference.

``E = 1/n sum_i sqrt(||M_i - M~_i||^2 / m)`` with ``M_i`` the i-th ABRDF, a
*column* of the BTF matrix: every (light, view, channel) value of one texel
in the coded (range-reduced) space the factorisation works in, ``m`` its
length and ``n`` the number of texels. (:func:`btfstore.factorize.accuracy.abrdf_rmse`
is the same measure with one ABRDF per texel *and channel*, for stored
matrices; for a single channel the two agree.)
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from cgstore.formats.errors import NumericalError, where

from .inputs import crop_btf, sample_svd
from .regions import Region, check_region, parse_region


def abrdf_rmse_columns(reference: np.ndarray, approx: np.ndarray) -> float:
    """Eq. 11 for two (m, n) matrices whose columns are ABRDFs.

    Examples
    --------
    >>> abrdf_rmse_columns(np.zeros((4, 2)), np.array([[1.0, 2.0]] * 4))
    1.5
    """
    reference = np.asarray(reference, np.float64)
    approx = np.asarray(approx, np.float64)
    if reference.shape != approx.shape:
        raise ValueError(f"ABRDF RMSE: shapes {reference.shape} and {approx.shape} differ")
    diff = reference - approx
    return float(np.mean(np.sqrt(np.mean(diff * diff, axis=0))))


def _column_sums(
    path: str | os.PathLike,
    group: str,
    region: Region,
    U: np.ndarray,
    Zs: list[np.ndarray],
    color_model: dict[str, Any],
    max_bytes: int,
) -> tuple[np.ndarray, int, np.ndarray]:
    from cgstore.formats.color_models import color_model_from_config

    from .source import BTFSource

    model = color_model_from_config(color_model)
    src = BTFSource.open(path, group)
    totals, count = np.zeros(len(Zs)), 0
    bias: np.ndarray | None = None
    for start, stop, block in src.iter_rows(
        region.y0, region.y0 + region.h, region.xs, max_bytes=max_bytes
    ):
        data = model.encode(block, axis=2)
        nl, nv, nc, by, bx = data.shape
        ref = data.reshape(nl * nv * nc, by * bx)
        rows = slice(start - region.y0, stop - region.y0)
        for i, Z in enumerate(Zs):
            diff = ref - U @ Z[:, rows].reshape(Z.shape[0], -1)
            col = np.sqrt(np.mean(diff * diff, axis=0))
            if not np.isfinite(col).all():
                raise NumericalError(
                    f"{where(path, group, 'reflectance')}: ABRDF RMSE is not finite in texel "
                    f"rows {start}:{stop}"
                )
            totals[i] += float(col.sum())
            if bias is None:
                bias = np.zeros((len(Zs), nc))
            bias[i] -= diff.reshape(-1, nc, by * bx).sum(axis=(0, 2))
        count += by * bx
    n_rows = U.shape[0]
    assert bias is not None
    return totals, count, bias / max(count * n_rows // bias.shape[1], 1)


def region_rmse(
    path: str | os.PathLike,
    group: str,
    region: Region | str,
    U: np.ndarray,
    Z: np.ndarray | list[np.ndarray],
    color_model: dict[str, Any],
    *,
    max_bytes: int = 64 * 2**20,
    with_bias: bool = False,
) -> float | list[float] | tuple[float | list[float], np.ndarray]:
    """Eq. 11 of ``U @ Z`` against the stored BTF in ``region``, one pass over its blocks.

    Parameters
    ----------
    path, group
        The reference BTF (a ``btf`` or a ``btf_factors`` store, read as linear
        RGB region by region), coded with ``color_model``.
    region
        ``x0,y0,w,h`` compared; ``Z`` must be (k, h, w).
    U
        (rows, k) basis, rows stacking (light, view, channel).
    Z
        (k, h, w) Sigma V^T, or a list of them (all scored in the same pass).
    color_model
        Configuration of the range reduction of the rows of ``U``.

    with_bias
        Also return the mean signed error ``mean(M~ - M)`` per coded channel
        (e.g. log Y, U/Y, V/Y: a brightness or colour shift).

    Returns
    -------
    float or list of float
        One error per ``Z``; with ``with_bias`` a pair (errors, bias) with
        bias (channel,) or (len(Z), channel).
    """
    from .regions import btf_extent

    region = parse_region(region)
    group, height, width = btf_extent(path, group)
    check_region(region, height, width, "error region", where(path, group))
    many = isinstance(Z, list | tuple)
    Zs = [np.asarray(z, np.float64) for z in (Z if many else [Z])]
    for z in Zs:
        if z.shape[1:] != (region.h, region.w):
            raise ValueError(f"ABRDF RMSE: Z is {z.shape[1:]}, the region {(region.h, region.w)}")
    totals, count, bias = _column_sums(
        path, group, region, np.asarray(U, np.float64), Zs, color_model, max_bytes
    )
    values = [float(t) / max(count, 1) for t in totals]
    if with_bias:
        return (values, bias) if many else (values[0], bias[0])
    return values if many else values[0]


def reference_error(
    path: str | os.PathLike,
    group: str,
    region: Region | str,
    rank: int,
    work_dir: str | os.PathLike,
    *,
    method: str = "auto",
    color_model: str = "yuv_log",
) -> float:
    """``E_ref``: Eq. 11 of the rank-``rank`` SVD of the region itself (the compressed truth)."""
    region = parse_region(region)
    crop_path = os.path.join(os.fspath(work_dir), "reference.h5")
    crop_group = crop_btf(path, group, region, crop_path, overwrite=True, compression="none")
    svd = sample_svd(crop_path, crop_group, rank, method=method, color_model=color_model)
    return region_rmse(path, group, region, svd.U, svd.Z, svd.color_model)

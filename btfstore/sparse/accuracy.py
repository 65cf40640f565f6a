"""Projection and reconstruction errors of the sparse method, in one coded channel (log Y).

Den Brok et al. report, in the log Y channel,

- the relative projection error ``||U (U^T B) - B||_F / ||B||_F`` (Table 1):
  ABRDF-wise this is :func:`btfstore.factorize.accuracy.projection_error`; ABTF-wise every
  p x p patch is projected and the patches are blended (equal weights) before
  comparing with ``B`` (:func:`abtf_projection_error`);
- the relative reconstruction error ``||U ((M U)^+ B~) - B||_F / ||B||_F``
  (Table 2, :func:`reconstruction_error`), reconstructing from the plan's
  images of a fully measured test BTF and comparing with all of it.

Both stream over texel-row blocks (with a halo of p - 1 rows for patches)
and accumulate in float64.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from cgstore.btfstore.factorize.matrix import BTFMatrix

from .patches import PatchGrid, blend_patches, extract_patches, halo_rows
from .sources import material_matrix


def relative_error(estimate: np.ndarray, reference: np.ndarray) -> float:
    """``||estimate - reference||_F / ||reference||_F`` in float64 (0 for a zero reference).

    Examples
    --------
    >>> round(relative_error(np.array([1.0, 2.0]), np.array([1.0, 1.0])), 12)
    0.707106781187
    """
    e = np.asarray(estimate, np.float64)
    r = np.asarray(reference, np.float64)
    nr = float(np.linalg.norm(r))
    return float(np.linalg.norm(e - r) / nr) if nr > 0 else 0.0


def project_abtf(images: np.ndarray, U: np.ndarray, p: int) -> np.ndarray:
    """Project every p x p patch of (n, ny, nx) images onto ``U`` and blend: (n, ny, nx).

    The products run in ``U``'s dtype.
    """
    n, ny, nx = images.shape
    images = np.asarray(images, U.dtype)
    if p == 1:
        X = images.reshape(n, -1)
        return (U @ (U.T @ X)).reshape(n, ny, nx)
    grid = PatchGrid(ny, nx, p, 1)
    cols = extract_patches(images, grid)
    return blend_patches(U @ (U.T @ cols), grid)


def _abtf_projection_block(
    matrix: BTFMatrix, y0: int, y1: int, U: np.ndarray, p: int
) -> tuple[float, float]:
    ny = matrix.shape5[3]
    nl, nv, _, _, nx = matrix.shape5
    a, b = halo_rows(y0, y1, ny, p)
    B = matrix.read(a, b)
    images = B.reshape(nl * nv, b - a, nx)
    proj = project_abtf(images, U, p)[:, y0 - a : y1 - a]
    ref = np.asarray(images[:, y0 - a : y1 - a], np.float64)
    R = proj - ref  # float64 whatever the product dtype
    return float(np.sum(R * R)), float(np.sum(ref * ref))


def abtf_projection_error(
    matrix: BTFMatrix,
    U: np.ndarray,
    patch_size: int,
    *,
    scheduler: Any = None,
    dtype: Any = np.float64,
) -> float:
    """Relative projection error of a one-channel BTF matrix onto an ABTF basis (all patches).

    Parameters
    ----------
    matrix
        One coded channel of the test material (``channels=(c,)``).
    U
        (n * p**2, k) eigen-ABTFs.
    patch_size
        p (1 gives the ABRDF projection error).
    dtype
        Of the block products (float32: half the time; the sums stay float64).
    """
    from cgstore.btfstore.factorize.distributed import get_runner

    U = np.asarray(U, dtype)
    r2, b2 = get_runner(scheduler).map_reduce(
        _abtf_projection_block, matrix, matrix.block_ranges(), U, int(patch_size)
    )
    return float(math.sqrt(r2 / b2)) if b2 > 0 else 0.0


def model_projection_error(
    model: Any,
    path: str | os.PathLike,
    group: str,
    *,
    channel: int = 0,
    rank: int | None = None,
    scheduler: Any = None,
    dtype: Any = np.float64,
) -> float:
    """Table 1: projection error of a stored test material on a model's channel basis."""
    matrix = material_matrix(path, group, channels=(channel,), color_model=model.color_model)
    return abtf_projection_error(
        matrix, model.basis(channel, rank), model.patch_size, scheduler=scheduler, dtype=dtype
    )


def _reconstruction_block(
    matrix: BTFMatrix, y0: int, y1: int, measurement: Any, recon: Any, channel: int
) -> tuple[float, float]:
    from .reconstruct import reconstruct_rows

    # only the compared channel is reconstructed: (nl, nv, 1, by, nx)
    est = reconstruct_rows(measurement, recon, y0, y1, decode=False, channels=[channel])
    ref = matrix.read(y0, y1)  # (nl * nv, by * nx) of the channel
    e = np.asarray(est[:, :, 0], np.float64).reshape(ref.shape[0], -1)
    R = e - ref
    return float(np.sum(R * R)), float(np.sum(ref * ref))


def reconstruction_error(
    model: Any,
    path: str | os.PathLike,
    group: str,
    *,
    plan: Any = None,
    channel: int = 0,
    rank: int | None = None,
    rcond: float | None = None,
    noise: Any = None,
    scheduler: Any = None,
    dtype: Any = np.float64,
) -> float:
    """Table 2: reconstruct a stored full BTF from its plan samples; error in one coded channel.

    Parameters
    ----------
    model, plan
        Basis and plan (default: the model's plan).
    path, group
        The fully measured test material (linear RGB).
    channel
        Coded channel compared (0 = log Y).
    noise
        Optional callable ``noise(images) -> images`` applied to the linear
        measured images (e.g. shot noise).
    dtype
        Of the block products (float32: half the time; the solve and the
        error sums stay float64).
    """
    from cgstore.btfstore.factorize.distributed import get_runner

    from .reconstruct import (
        DEFAULT_RCOND,
        ArrayMeasurement,
        make_reconstructor,
        stored_measurement,
    )

    recon = make_reconstructor(
        model, plan, rank=rank, rcond=DEFAULT_RCOND if rcond is None else rcond, dtype=dtype
    )
    plan = plan if plan is not None else model.plan
    measurement: Any = stored_measurement(path, group, model, plan)
    if noise is not None:
        ny, nx = measurement.shape
        from cgstore.formats.color_models import color_model_from_config

        coded = measurement.read(0, ny)
        linear = (
            color_model_from_config(model.color_model).decode(coded, axis=1)
            if model.color_model is not None
            else coded
        )
        measurement = ArrayMeasurement(np.asarray(noise(linear)), model.color_model)
    matrix = material_matrix(path, group, channels=(channel,), color_model=model.color_model)
    r2, b2 = get_runner(scheduler).map_reduce(
        _reconstruction_block, matrix, matrix.block_ranges(), measurement, recon, channel
    )
    return float(math.sqrt(r2 / b2)) if b2 > 0 else 0.0

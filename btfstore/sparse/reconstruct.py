"""Sparse reconstruction (Den Brok et al., Eq. 3): ``B ~= U (M U)^+ B~``, out of core over texels.

The measurement ``B~`` holds the plan's images (one per measured (light,
view) pair, all channels). It is range-reduced with the basis's colour
model, then per coded channel the coefficients are the least-squares
solution ``C = (M U)^+ B~`` computed from an SVD of ``M U`` with an explicit
``rcond`` (singular values below ``rcond * s_max`` are dropped and reported).
Plans whose ``kappa(M U)`` exceeds ``max_kappa`` (duplicated or nearly
collinear rows) are refused with a :class:`~formats.errors.NumericalError`
rather than silently solved.

- ABRDF-wise (p = 1): every texel's ABRDF is ``U C``.
- ABTF-wise (p > 1): every p x p patch (all of them, overlapping) is
  reconstructed from its ``p**2 n_s`` measured values, and texels average the
  patches covering them with equal weights.

The result is written as a ``btf`` (range reduction undone: linear RGB, or
kept coded) or as ``btf_factors`` (per channel ``U`` and the coefficient
images; for ABTFs the blend is folded into ``p**2 k`` components, so decoding
is exact). Blocks of texel rows are computed one at a time (in-process) or
as tasks on a Dask cluster; a block reads only the measured images of its
rows plus a halo of ``p - 1`` rows.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats.color_models import color_model_from_config
from cgstore.formats.errors import NumericalError, ParameterError
from cgstore.formats.progress import Progress, notify

from .measurements import ArrayMeasurement, StoredMeasurement, _space_of, stored_measurement
from .patches import PatchGrid, extract_patches, halo_rows
from .sampling_plans import MAX_KAPPA, Plan, check_sample_count, measured_rows
from .solve import (
    DEFAULT_RCOND,
    LstsqResult,
    duplicate_samples,
    lstsq,
    pseudo_inverse,
)

if TYPE_CHECKING:
    import dask.array as da

__all__ = [
    "DEFAULT_RCOND",
    "ArrayMeasurement",
    "LstsqResult",
    "ReconstructionReport",
    "Reconstructor",
    "StoredMeasurement",
    "coefficient_rows",
    "duplicate_samples",
    "lstsq",
    "make_reconstructor",
    "pseudo_inverse",
    "reconstruct",
    "reconstruct_rows",
    "residual_rows",
    "stored_measurement",
]


#: Default relative cut-off of singular values in the least-squares solve.
@dataclass
class Reconstructor:
    """Per-channel operators of a sparse reconstruction (picklable, sent to Dask workers).

    Parameters
    ----------
    U
        One (n_dir * p**2, k_c) basis per coded channel.
    P
        One (k_c, n_s * p**2) pseudo-inverse ``(M U)^+`` per channel.
    patch_size
        p.
    n_light, n_view
        Output directions.
    kappa, rank
        Per channel, from the solve.
    """

    U: list[np.ndarray]
    P: list[np.ndarray]
    patch_size: int
    n_light: int
    n_view: int
    kappa: list[float]
    rank: list[int]
    color_model: dict[str, Any] | None = None

    @property
    def n_channels(self) -> int:
        return len(self.U)

    def coefficients(self, coded: np.ndarray, channel: int) -> tuple[np.ndarray, PatchGrid | None]:
        """Coefficients of one channel of a measured block (n_s, channels, by, nx)."""
        images = np.asarray(coded[:, channel], self.U[channel].dtype)
        ns, by, nx = images.shape
        p = self.patch_size
        if p == 1:
            return self.P[channel] @ images.reshape(ns, by * nx), None
        grid = PatchGrid(by, nx, p, 1)
        return self.P[channel] @ extract_patches(images, grid), grid

    def coded_block(
        self,
        coded: np.ndarray,
        channels: list[int] | None = None,
        rows: tuple[int, int] | None = None,
    ) -> np.ndarray:
        """Reconstructed coded values (n_light, n_view, channels, rows, nx) of a measured block.

        ``channels`` restricts the work to some coded channels (e.g. ``[0]``
        for an error in log Y); ``rows = (r0, r1)`` to texel rows ``r0:r1`` of
        the block (the rest is a halo that only supplies patches).

        ABTFs are blended inside one product: texel ``t`` averages
        ``U_o c_{t - o}`` over the patch offsets ``o``, which is
        ``U.reshape(n_dir, p^2 k) @ S`` with ``S`` stacking, per offset, the
        coefficients of the patch with origin ``t - o`` (zero where it does
        not exist), divided by the texel's coverage — the flops of ``U @ C``
        for the patches without its ``p^2``-times larger output or a blend pass.
        """
        ns, nc, by, nx = coded.shape
        r0, r1 = rows if rows is not None else (0, by)
        chans = list(range(nc)) if channels is None else [int(c) for c in channels]
        n_dir = self.n_light * self.n_view
        out = np.empty((n_dir, len(chans), r1 - r0, nx), np.float64)
        for i, c in enumerate(chans):
            C, grid = self.coefficients(coded, c)
            if grid is None:
                out[:, i] = (self.U[c] @ C[:, r0 * nx : r1 * nx]).reshape(n_dir, r1 - r0, nx)
                continue
            S = stacked_coefficients(C, grid, r0, r1)
            X = self.U[c].reshape(n_dir, -1) @ S.reshape(S.shape[0] * S.shape[1], -1)
            cov = grid.coverage()[r0:r1]
            out[:, i] = X.reshape(n_dir, r1 - r0, nx) / cov[None]
        return out.reshape(self.n_light, self.n_view, len(chans), r1 - r0, nx)

    def residual_sums(self, coded: np.ndarray) -> np.ndarray:
        """(channels, 2): ``||M U C - B~||^2`` and ``||B~||^2`` of a measured block."""
        out = np.zeros((coded.shape[1], 2))
        p = self.patch_size
        for c in range(coded.shape[1]):
            C, grid = self.coefficients(coded, c)
            images = np.asarray(coded[:, c], np.float64)
            Bt = (
                images.reshape(images.shape[0], -1)
                if grid is None
                else extract_patches(images, grid)
            )
            MU = _rows_of(self.U[c], self.sample_dirs, p)
            R = MU @ C - Bt
            out[c] = (float(np.sum(R * R)), float(np.sum(Bt * Bt)))
        return out

    sample_dirs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def stacked_coefficients(C: np.ndarray, grid: PatchGrid, r0: int, r1: int) -> np.ndarray:
    """(p^2, k, r1 - r0, nx): per offset ``o = (py, px)``, at texel ``t`` of rows ``r0:r1``
    (block coordinates), the coefficients of the patch with origin ``t - o`` (0 where there is
    none). ``sum_o U_o S_o / coverage`` is the blended ABTF reconstruction."""
    p = grid.p
    k = C.shape[0]
    gy, gx = grid.shape
    Cw = C.reshape(k, gy, gx)
    S = np.zeros((p * p, k, r1 - r0, grid.nx), C.dtype)
    for py in range(p):
        # texel row y takes the patch with origin row y - py, if that patch exists
        lo, hi = max(r0, py), min(r1, py + gy)
        if hi <= lo:
            continue
        for px in range(p):
            S[py * p + px, :, lo - r0 : hi - r0, px : px + gx] = Cw[:, lo - py : hi - py]
    return S


def _rows_of(U: np.ndarray, dirs: np.ndarray, p: int) -> np.ndarray:
    return measured_rows(U, dirs, p)


def make_reconstructor(
    model: Any,
    plan: Plan | None = None,
    *,
    rank: int | None = None,
    rcond: float = DEFAULT_RCOND,
    max_kappa: float = MAX_KAPPA,
    dtype: Any = np.float64,
) -> Reconstructor:
    """Check a plan against a model and precompute ``(M U)^+`` per channel.

    Parameters
    ----------
    model
        :class:`~btfstore.sparse.linear_models.LinearModel`.
    plan
        The plan (default: the model's stored plan).
    rank
        Use the first ``rank`` basis vectors of each channel.
    rcond, max_kappa
        See :func:`pseudo_inverse`.
    dtype
        float64 or float32 for the block products (the solve is float64).

    Raises
    ------
    ParameterError
        No plan, indices outside the sampling, or fewer samples than
        ``ceil(k / p^2)`` (the message names the minimum).
    NumericalError
        Duplicated samples, or kappa above ``max_kappa``.
    """
    plan = plan if plan is not None else model.plan
    if plan is None:
        raise ParameterError("no sampling plan: make one with `cgstore btf plan` or pass plan=")
    if plan.n_samples == 0 or plan.light.max() >= model.n_light or plan.view.max() >= model.n_view:
        raise ParameterError(
            f"plan indices exceed the model's {model.n_light} lights x {model.n_view} views"
        )
    dups = duplicate_samples(plan)
    if dups:
        raise NumericalError(
            f"plan measures {len(dups)} (light, view) pairs more than once, e.g. {dups[:3]}: "
            "duplicated rows of M U make kappa infinite; remove them"
        )
    p = model.patch_size
    dirs = plan.direction_index(model.n_view)
    Us, Ps, kappas, ranks = [], [], [], []
    for c in range(len(model.bases)):
        U = model.basis(c, rank)
        check_sample_count(plan.n_samples, U.shape[1], p)
        P, kappa, r = pseudo_inverse(
            measured_rows(U, dirs, p),
            rcond=rcond,
            max_kappa=max_kappa,
            what=f"basis {model.cluster}/{model.channels[c]}: M U",
        )
        Us.append(np.ascontiguousarray(U, dtype))
        Ps.append(np.ascontiguousarray(P, dtype))
        kappas.append(kappa)
        ranks.append(r)
    return Reconstructor(
        Us, Ps, p, model.n_light, model.n_view, kappas, ranks, model.color_model, sample_dirs=dirs
    )


# --------------------------------------------------------------------------- blocks


def reconstruct_rows(
    measurement: Any,
    recon: Reconstructor,
    y0: int,
    y1: int,
    *,
    decode: bool = True,
    channels: list[int] | None = None,
) -> np.ndarray:
    """Reconstructed (n_light, n_view, channels, y1 - y0, nx) float32 of texel rows ``y0:y1``.

    ``channels`` (coded, only with ``decode=False``) restricts the work to those channels.
    """
    if channels is not None and decode and recon.color_model is not None:
        raise ValueError("decoding needs every coded channel; pass decode=False with channels")
    ny = measurement.shape[0]
    a, b = halo_rows(y0, y1, ny, recon.patch_size) if recon.patch_size > 1 else (y0, y1)
    coded = recon.coded_block(measurement.read(a, b), channels, rows=(y0 - a, y1 - a))
    if decode and recon.color_model is not None:
        with np.errstate(over="ignore"):
            coded = color_model_from_config(recon.color_model).decode(coded, axis=2)
    _check_float32_range(coded, y0, recon)
    return np.asarray(coded, np.float32)


def _check_float32_range(values: np.ndarray, y0: int, recon: Reconstructor) -> None:
    """Raise where a reconstructed value is not finite in float32 (say which and how many)."""
    big = np.finfo(np.float32).max
    bad = ~(np.abs(values) <= big)  # also NaN
    if not bad.any():
        return
    li, vi, c, y, x = (int(i[0]) for i in np.nonzero(bad))
    raise NumericalError(
        f"reconstruction: {int(bad.sum())} values of texel rows {y0}:{y0 + values.shape[3]} "
        f"are not finite in float32 (first at light {li}, view {vi}, channel {c}, "
        f"texel ({y0 + y}, {x}): {float(values[li, vi, c, y, x]):.3g}); the linear model "
        f"extrapolates far outside the data there (kappa(M U) = "
        f"{', '.join(f'{k:.3g}' for k in recon.kappa)}) — use an optimised plan, more samples, "
        "an ABTF model or fewer basis vectors"
    )


def coefficient_rows(measurement: Any, recon: Reconstructor, y0: int, y1: int) -> np.ndarray:
    """``btf_factors`` V of rows ``y0:y1``: (channels, components, y1 - y0, nx), zero padded.

    ABRDFs: the coefficients ``C``. ABTFs: for offset ``o = (py, px)`` and
    vector ``j``, component ``o * k + j`` at texel ``t`` is the coefficient of
    the patch with origin ``t - o`` divided by the texel's coverage (0 where
    that patch does not exist), so ``sum_o U_o V_o`` is the blended result.
    """
    ny, nx = measurement.shape
    p = recon.patch_size
    a, b = halo_rows(y0, y1, ny, p) if p > 1 else (y0, y1)
    coded = measurement.read(a, b)
    kmax = max(U.shape[1] for U in recon.U) * p * p
    out = np.zeros((recon.n_channels, kmax, y1 - y0, nx), np.float32)
    cov = PatchGrid(ny, nx, p, 1).coverage()[y0:y1] if p > 1 else None
    for c in range(recon.n_channels):
        C, grid = recon.coefficients(coded, c)
        k = C.shape[0]
        if grid is None:
            out[c, :k] = C.reshape(k, y1 - y0, nx)
            continue
        S = stacked_coefficients(C, grid, y0 - a, y1 - a) / cov[None, None]
        out[c, : p * p * k] = S.reshape(p * p * k, y1 - y0, nx)
    return out


def residual_rows(measurement: Any, recon: Reconstructor, y0: int, y1: int) -> np.ndarray:
    """(channels, 2) squared residual and squared norm of the measured values of rows ``y0:y1``.

    ABTF rows are whole patch rows; a block owns the patches whose origin row
    lies in ``y0:y1``.
    """
    p = recon.patch_size
    ny = measurement.shape[0]
    if p == 1:
        return recon.residual_sums(measurement.read(y0, y1))
    top = min(y1, ny - p + 1)
    if top <= y0:
        return np.zeros((recon.n_channels, 2))
    return recon.residual_sums(measurement.read(y0, top + p - 1))


# --------------------------------------------------------------------------- driver


@dataclass
class ReconstructionReport:
    """What a reconstruction did.

    Attributes
    ----------
    kappa
        kappa(M U) per channel.
    rank
        Singular values kept per channel (of ``k``).
    residual
        ``||M U C - B~||_F / ||B~||_F`` per channel (coded values).
    samples, patch_size, output, group, seconds
        Plan size, p, written file and group, wall time [s].
    """

    channels: list[str]
    kappa: list[float]
    rank: list[int]
    residual: list[float] = field(default_factory=list)
    samples: int = 0
    patch_size: int = 1
    output: str = ""
    group: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _blocks(ny: int, rows: int) -> list[tuple[int, int]]:
    return [(y0, min(ny, y0 + rows)) for y0 in range(0, ny, max(1, rows))]


def _default_rows(recon: Reconstructor, nx: int, max_bytes: int) -> int:
    per_row = recon.n_light * recon.n_view * recon.n_channels * nx * 8 * max(recon.patch_size**2, 1)
    return int(max(1, max_bytes // max(per_row, 1)))


def reconstruct(
    model: Any,
    measurement: Any,
    out_path: str | os.PathLike,
    out_group: str | None = None,
    *,
    plan: Plan | None = None,
    output: str = "btf",
    decode: bool = True,
    rank: int | None = None,
    rcond: float = DEFAULT_RCOND,
    max_kappa: float = MAX_KAPPA,
    dtype: Any = np.float64,
    rows_per_block: int | None = None,
    max_bytes: int = 64 * 2**20,
    scheduler: Any = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> ReconstructionReport:
    """Reconstruct a full BTF from a sparse measurement and write it.

    Parameters
    ----------
    model
        :class:`~btfstore.sparse.linear_models.LinearModel` (with its plan, or pass ``plan``).
    measurement
        :class:`StoredMeasurement` (see :func:`stored_measurement`) or
        :class:`ArrayMeasurement`.
    out_path, out_group
        Target store (created, or updated if it exists) and group
        (default ``btf/reconstructed`` or ``btf_factors/reconstructed``).
    output
        ``"btf"`` or ``"btf_factors"``.
    decode
        ``btf`` output: undo the range reduction (linear RGB); ``False``
        keeps the coded channels (``color_space`` of the model).
    rank, rcond, max_kappa, dtype
        See :func:`make_reconstructor`.
    rows_per_block
        Texel rows per block (default: about ``max_bytes`` of work per block).
    scheduler
        ``None`` (in-process), a ``distributed.Client`` or a runner: blocks
        become tasks on the cluster and are written here as they arrive.
    progress
        Optional :class:`~formats.progress.Progress`: an event per block of texel
        rows (``advance`` its rows, ``total`` the measured rows).

    Returns
    -------
    ReconstructionReport
    """
    from cgstore.btfstore.factorize.distributed import get_runner
    from cgstore.formats import store
    from cgstore.formats.schemas import btf, btf_factors

    t0 = time.perf_counter()
    plan = plan if plan is not None else model.plan
    recon = make_reconstructor(
        model, plan, rank=rank, rcond=rcond, max_kappa=max_kappa, dtype=dtype
    )
    ny, nx = measurement.shape
    if model.patch_size > min(ny, nx):
        raise ParameterError(
            f"patch size {model.patch_size} exceeds the {ny} x {nx} measured texels"
        )
    rows = int(rows_per_block or _default_rows(recon, nx, max_bytes))
    ranges = _blocks(ny, rows)
    runner = get_runner(scheduler)
    sums = runner.map_reduce(_residual_task, measurement, ranges, recon)
    residual = [float(math.sqrt(r / b)) if b > 0 else 0.0 for r, b in sums]
    nc = recon.n_channels
    coded_names = list(model.channels)
    config = model.color_model
    if output == "btf":
        fn, shape_of = _btf_task, (lambda y0, y1: (model.n_light, model.n_view, nc, y1 - y0, nx))
        extra: tuple = (decode,)
    elif output == "btf_factors":
        fn = _factor_task
        kmax = max(U.shape[1] for U in recon.U) * recon.patch_size**2
        shape_of = lambda y0, y1: (nc, kmax, y1 - y0, nx)  # noqa: E731
        extra = ()
    else:
        raise ParameterError(f"unknown output {output!r}; use 'btf' or 'btf_factors'")
    data = _lazy_rows(runner, fn, measurement, recon, ranges, shape_of, extra, progress)
    angles = (model.light_theta, model.light_phi, model.view_theta, model.view_phi)
    space = (
        _space_of(config)
        if config is not None
        else getattr(measurement, "color_space", "linear_rgb")
    )
    if output == "btf":
        decoded = decode and config is not None
        ds = btf.from_numpy(
            data,
            *angles,
            channel=color_model_from_config(config).decoded_names(coded_names)
            if decoded
            else coded_names,
            color_space="linear_rgb" if decoded else space,
            sampling=model.sampling,
            reader="cgstore.btfstore.sparse.reconstruct",
            source_file=_source_name(measurement),
            **({} if decoded or config is None else {"color_model": json.dumps(config)}),
        )
        chunks = {"light": model.n_light, "view": model.n_view, "y": 1, "x": min(nx, 16)}
        out_group = out_group or "btf/reconstructed"
    else:
        p2 = recon.patch_size**2
        kmax = data.shape[1]
        U = np.zeros((nc, model.n_directions, kmax), np.float32)
        for c, Uc in enumerate(recon.U):
            k = Uc.shape[1]
            # component o * k + j is row group o of basis vector j
            U[c, :, : p2 * k] = Uc.reshape(model.n_directions, p2 * k)
        ds = btf_factors.from_numpy(
            U,
            np.ones((nc, kmax)),
            data,
            *angles,
            channel=coded_names,
            rank=[Uc.shape[1] * p2 for Uc in recon.U],
            color_space=space,
            sampling=model.sampling,
            reader="cgstore.btfstore.sparse.reconstruct",
            source_file=_source_name(measurement),
            **({"color_model": json.dumps(config)} if config is not None else {}),
        )
        chunks = {"component": 16, "y": 1, "x": min(nx, 16)}
        out_group = out_group or "btf_factors/reconstructed"
    out = os.fspath(out_path)
    if_exists = "replace_group" if overwrite else "fail"
    store.write_dataset(out, out_group, ds, chunks=chunks, if_exists=if_exists)
    return ReconstructionReport(
        channels=coded_names,
        kappa=recon.kappa,
        rank=recon.rank,
        residual=residual,
        samples=plan.n_samples,
        patch_size=recon.patch_size,
        output=out,
        group="/" + out_group.strip("/"),
        seconds=time.perf_counter() - t0,
    )


def _source_name(measurement: Any) -> str:
    if isinstance(measurement, StoredMeasurement):
        return f"{measurement.path}:{measurement.group}"
    return "in-memory measurement"


# Block tasks have the runner signature fn(source, y0, y1, *args).
def _residual_task(measurement: Any, y0: int, y1: int, recon: Reconstructor) -> tuple:
    sums = residual_rows(measurement, recon, y0, y1)
    return tuple((float(r), float(b)) for r, b in sums)


def _btf_task(measurement: Any, y0: int, y1: int, recon: Reconstructor, decode: bool) -> np.ndarray:
    return reconstruct_rows(measurement, recon, y0, y1, decode=decode)


def _factor_task(measurement: Any, y0: int, y1: int, recon: Reconstructor) -> np.ndarray:
    return coefficient_rows(measurement, recon, y0, y1)


def _lazy_rows(
    runner: Any,
    fn: Callable,
    measurement: Any,
    recon: Reconstructor,
    ranges: list[tuple[int, int]],
    shape_of: Callable[[int, int], tuple[int, ...]],
    extra: tuple,
    progress: Progress | None,
) -> da.Array:
    """A dask array of the row blocks, concatenated along the texel-row axis (axis -2)."""
    import dask
    import dask.array as da
    from cgstore.btfstore.factorize.distributed import DaskRunner

    total = int(ranges[-1][1]) if ranges else 0

    def tick(block: np.ndarray, rows: int) -> np.ndarray:
        notify(progress, f"reconstructed {rows} texel rows", advance=rows, total=total)
        return block

    parts = []
    if isinstance(runner, DaskRunner):
        shared = runner.client.scatter(recon, broadcast=True)
        futures = [
            runner.client.submit(fn, measurement, y0, y1, shared, *extra, pure=False)
            for y0, y1 in ranges
        ]
        for (y0, y1), fut in zip(ranges, futures, strict=True):
            parts.append(
                da.from_delayed(
                    dask.delayed(tick)(dask.delayed(_fetch)(fut), y1 - y0),
                    shape_of(y0, y1),
                    np.float32,
                )
            )
    else:
        for y0, y1 in ranges:
            value = dask.delayed(fn, pure=False)(measurement, y0, y1, recon, *extra)
            parts.append(
                da.from_delayed(dask.delayed(tick)(value, y1 - y0), shape_of(y0, y1), np.float32)
            )
    return da.concatenate(parts, axis=-2)


def _fetch(future: Any) -> np.ndarray:
    return future.result() if hasattr(future, "result") else future

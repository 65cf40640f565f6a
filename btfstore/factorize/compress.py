"""The paper's compression pipeline: range reduction, per-channel truncated SVDs, ``btf_factors``.

A stored ``btf`` (linear RGB) is range-reduced block by block with a
:mod:`formats.color_models` coder (default ``yuv_log``: log Y, U/Y, V/Y, as
in Den Brok et al., sec. 3.1), then factorised out of core:

- ``layout="dfmf"`` (default; Bonn's decorrelated full matrix factorisation):
  one truncated SVD per coded channel, with its own rank (paper: 200 for
  log Y, 100 each for U/Y and V/Y);
- ``layout="fmf"``: one SVD of all channels stacked in the rows.

The factors are written as a ``btf_factors`` dataset (see
:mod:`formats.schemas.btf_factors`): ``U`` (group, row, component), ``S``,
``V`` (group, component, y, x), zero-padded to the largest rank, with the
colour model's configuration in ``color_model`` so decoding is exact.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats.errors import ParameterError, where
from cgstore.formats.progress import Progress, ProgressEvent, notify

from .empca import SVDResult, empca
from .matrix import BTFMatrix
from .merge import merged_svd

if TYPE_CHECKING:
    import xarray as xr

#: The paper's ranks for (log Y, U/Y, V/Y).
PAPER_RANKS = (200, 100, 100)


@dataclass
class GroupReport:
    """How one channel group was fitted."""

    channels: list[str]
    rank: int
    relative_error: float
    iterations: int
    passes: int
    converged: bool
    seconds: float  # of the whole fit: the groups share their passes


@dataclass
class CompressionReport:
    """What :func:`compress_btf` did."""

    method: str
    layout: str
    color_model: dict[str, Any] | None
    groups: list[GroupReport] = field(default_factory=list)
    output: str = ""
    group: str = ""
    #: How the stored layout was read (aligned blocks, chunk-aligned bands or a scratch rechunk).
    read_plan: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)


def _source_metadata(path: str | os.PathLike, group: str) -> xr.Dataset:
    from cgstore.formats import store

    ds = store.open_dataset(path, group, decode=False)
    kind = ds.attrs.get("cgstore_kind")
    if kind != "btf":
        raise ParameterError(f"{where(path, group)}: is a {kind!r} dataset, expected 'btf'")
    return ds


def parse_ranks(text: str | int | tuple[int, ...] | list[int]) -> tuple[int, ...]:
    """``"200,100,100"`` -> ``(200, 100, 100)``; every rank must be >= 1.

    Examples
    --------
    >>> parse_ranks("200, 100,100")
    (200, 100, 100)
    """
    if isinstance(text, int | np.integer):
        values = [int(text)]
    elif isinstance(text, str):
        try:
            values = [int(t) for t in text.split(",") if t.strip()]
        except ValueError:
            raise ParameterError(
                f"ranks must be integers separated by commas, got {text!r}"
            ) from None
    else:
        values = [int(v) for v in text]
    if not values or any(v < 1 for v in values):
        raise ParameterError(f"ranks must be >= 1, got {text!r}")
    return tuple(values)


class _Relabel:
    """Forwards EM-PCA pass events with the channel group named (``group 0`` -> ``logY``)."""

    def __init__(self, progress: Progress, labels: list[str]) -> None:
        self.progress, self.labels = progress, labels

    def __call__(self, event: ProgressEvent) -> None:
        text = str(event)
        if event.part is not None:
            text = text.replace(f"group {event.part}", self.labels[event.part], 1)
        notify(self.progress, text, advance=event.advance, value=event.value, part=event.part)


def fit_groups(
    matrix: BTFMatrix,
    groups: Any,
    ranks: Any,
    method: str,
    *,
    scheduler: Any = None,
    on_pass: Progress | None = None,
    **options: Any,
) -> list[SVDResult]:
    """Truncated SVDs (with V) of the channel groups of one matrix, sharing passes over the data.

    ``groups`` are channel-index tuples (or ``None`` for one group of all rows);
    ``method`` is ``"empca"`` (:func:`btfstore.factorize.empca.empca_groups`) or
    ``"merge"`` (:func:`btfstore.factorize.merge.merged_svd_groups`).
    """
    from .empca import empca_groups
    from .merge import merged_svd_groups

    if method == "empca":
        return empca_groups(
            matrix,
            groups,
            list(ranks),
            compute_v=True,
            scheduler=scheduler,
            progress=on_pass,
            **options,
        )
    if method == "merge":
        return merged_svd_groups(
            matrix,
            groups,
            list(ranks),
            compute_v=True,
            scheduler=scheduler,
            progress=on_pass,
            **_merge_options(options),
        )
    raise ParameterError(f"unknown method {method!r}; use 'empca' or 'merge'")


#: Options of :func:`fit_groups` that eigenspace merging takes (the rest are EM-PCA's).
MERGE_OPTIONS = ("oversample", "center", "block_texels", "form", "scratch_dir")


def _merge_options(options: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in options.items() if k in MERGE_OPTIONS}


def fit_group(
    matrix: BTFMatrix, rank: int, method: str, *, scheduler: Any = None, **options: Any
) -> SVDResult:
    """Truncated SVD (with V) of one channel group by ``method`` ``"empca"`` or ``"merge"``."""
    if method == "empca":
        return empca(matrix, rank, compute_v=True, scheduler=scheduler, **options)
    if method == "merge":
        return merged_svd(
            matrix, rank, compute_v=True, scheduler=scheduler, **_merge_options(options)
        )
    raise ParameterError(f"unknown method {method!r}; use 'empca' or 'merge'")


def compress_btf(
    path: str | os.PathLike,
    group: str | None,
    out_path: str | os.PathLike,
    out_group: str | None = None,
    *,
    ranks: Any = PAPER_RANKS,
    method: str = "empca",
    layout: str = "dfmf",
    color_model: str | dict[str, Any] | None = "yuv_log",
    scheduler: Any = None,
    rows_per_block: int | None = None,
    overwrite: bool = False,
    factor_dtype: str = "float32",
    progress: Progress | None = None,
    on_pass: Progress | None = None,
    **options: Any,
) -> CompressionReport:
    """Compress a stored ``btf`` into a ``btf_factors`` dataset.

    Parameters
    ----------
    path, group
        Source store and its ``btf`` group (``None``: the only dataset).
    out_path, out_group
        Target store (created, or updated atomically if it exists; it may be
        the source file) and group (default ``btf_factors/<source name>``).
    ranks
        One rank per channel group (``"200,100,100"`` or a tuple); a single
        rank applies to every group. Ranks above ``min(rows, texels)`` are
        capped.
    method
        ``"empca"`` (iterative, :func:`btfstore.factorize.empca.empca`) or ``"merge"``
        (one pass, :func:`btfstore.factorize.merge.merged_svd`).
    layout
        ``"dfmf"`` (one group per channel) or ``"fmf"`` (one group).
    color_model
        Name or configuration of the range reduction applied to linear RGB
        (``None`` or ``"rgb"``: none). Ignored (must be ``None``) when the
        source is already range-reduced.
    scheduler
        ``None`` (in-process), a ``distributed.Client`` or a runner; for an
        address use :func:`btfstore.factorize.distributed.connect`.
    rows_per_block
        Texel rows per column block (default: about 64 MiB per block).
    overwrite
        Replace ``out_group`` if ``out_path`` already holds it (other groups are kept).
    factor_dtype
        dtype of the stored U and V.
    progress
        Optional :class:`~formats.progress.Progress`: an event after each group.
    on_pass
        Optional :class:`~formats.progress.Progress`: an event after every EM-PCA
        pass, e.g. ``"logY: pass 3, rel. error 1.2e-02"`` (``value`` the error),
        and one (``part`` ``None``) naming how the stored layout is read,
        ``"read plan: bands (...)"`` (also in ``report.read_plan``).
    **options
        Passed to the fitting method (``tol``, ``max_iter``, ``oversample``, ``seed``,
        ``compute_dtype``, ``scratch_dir``; merging: ``oversample``, ``center``,
        ``block_texels``, ``form``, ``scratch_dir``).

    Returns
    -------
    CompressionReport
    """
    from cgstore.formats import store
    from cgstore.formats.color_models import color_model_from_config, get_color_model
    from cgstore.formats.schemas import btf_factors

    group = store.resolve_group(path, group)
    src = _source_metadata(path, group)
    names = [str(c) for c in src["channel"].values]
    space = src.attrs["color_space"]
    model = None
    if color_model is not None and color_model != "rgb":
        if space != "linear_rgb":
            raise ParameterError(
                f"{where(path, group)}: data is already in color_space {space!r}; "
                "pass color_model=None (--color-model rgb)"
            )
        model = (
            get_color_model(color_model)
            if isinstance(color_model, str)
            else color_model_from_config(color_model)
        )
    config = model.config() if model is not None else None
    out_space = model.color_space if model is not None else space
    coded_names = model.coded_names(names) if model is not None else names
    nc = len(names)
    if layout == "dfmf":
        group_channels = [(c,) for c in range(nc)]
    elif layout == "fmf":
        group_channels = [tuple(range(nc))]
    else:
        raise ParameterError(f"unknown layout {layout!r}; use 'dfmf' or 'fmf'")
    ranks = parse_ranks(ranks)
    if len(ranks) == 1:
        ranks = ranks * len(group_channels)
    if len(ranks) != len(group_channels):
        raise ParameterError(
            f"{where(path, group)}: {len(ranks)} ranks given for {len(group_channels)} channel "
            f"groups ({layout}); give one rank or {len(group_channels)}"
        )
    report = CompressionReport(method, layout, config)
    # one matrix of every coded channel; all groups are fitted from the same passes
    matrix = BTFMatrix(os.fspath(path), group, color_model=config, rows_per_block=rows_per_block)
    groups = None if layout == "fmf" else tuple(group_channels)
    labels = ["+".join(coded_names[c] for c in ch) for ch in group_channels]
    t0 = time.perf_counter()
    results = fit_groups(
        matrix,
        groups,
        ranks,
        method,
        scheduler=scheduler,
        on_pass=None if on_pass is None else _Relabel(on_pass, labels),
        **options,
    )
    seconds = time.perf_counter() - t0
    report.read_plan = results[0].read_plan
    for channels, res in zip(group_channels, results, strict=True):
        label = [coded_names[c] for c in channels]
        report.groups.append(
            GroupReport(
                label,
                int(res.S.size),
                res.relative_error,
                res.iterations,
                res.passes,
                res.converged,
                seconds,
            )
        )
        message = f"{'+'.join(label)}: rank {res.S.size}, rel. error {res.relative_error:.3e}"
        notify(progress, message, advance=1, total=len(results), value=res.relative_error)
    nl, nv, _, ny, nx = matrix.shape5
    kmax = max(r.S.size for r in results)
    n_row = results[0].U.shape[0]
    U = np.zeros((len(results), n_row, kmax), factor_dtype)
    S = np.zeros((len(results), kmax), np.float64)
    V = np.zeros((len(results), kmax, ny, nx), factor_dtype)
    for g, r in enumerate(results):
        k = r.S.size
        U[g, :, :k] = r.U
        S[g, :k] = r.S
        V[g, :k] = r.V.reshape(k, ny, nx)
    mean = None
    if any(r.mean is not None for r in results):
        mean = np.stack([r.mean for r in results]).astype(factor_dtype)
    ds = btf_factors.from_numpy(
        U,
        S,
        V,
        src["light_theta"].values,
        src["light_phi"].values,
        src["view_theta"].values,
        src["view_phi"].values,
        channel=coded_names,
        rank=[r.S.size for r in results],
        mean=mean,
        color_space=out_space,
        sampling=src.attrs.get("sampling", "custom"),
        color_model=json.dumps(config) if config is not None else None,
        source_file=f"{os.fspath(path)}:{group}",
        reader=f"cgstore.btfstore.factorize.compress ({method}, {layout})",
    )
    if ds.attrs.get("color_model") is None:
        ds.attrs.pop("color_model", None)
    src.close()
    out_group = out_group or "btf_factors/" + group.rsplit("/", 1)[-1]
    out = os.fspath(out_path)
    if_exists = "replace_group" if overwrite else "fail"
    report.group = store.write_dataset(out, out_group, ds, if_exists=if_exists)
    report.output = out
    return report

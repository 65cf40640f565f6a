"""Per-cluster linear models of ABRDFs and ABTFs (Den Brok et al., sec. 3.2-3.3 and 4.1).

For each training material and each range-reduced channel (log Y, U/Y, V/Y)
an eigenspace model is fitted to its columns — ABRDFs (``patch_size`` 1) or
p x p ABTF patches (non-overlapping as in the paper; ``fit_stride < p`` takes
overlapping ones, for crops too small to hold as many patches as the rank
asks) — block by block over texel rows
(:func:`btfstore.factorize.merge.fit_model` per block, merged pairwise in a tree). The
per-material models (paper: 200 / 100 / 100 components) are then merged per
cluster (:func:`btfstore.factorize.merge.merge_tree`) into the cluster basis (paper:
2048 vectors). Everything is capped by what the data supports (the number
of rows and of columns).

A :class:`LinearModel` is stored as one ``btf_basis`` group per channel,
``btf_basis/<cluster>/<channel>``, carrying its training materials, p, rank,
singular values, the range reduction (``color_model``) and the direction
sampling (``light_theta`` ... as attributes in radians). A sampling plan
(:mod:`btfstore.sparse.sampling_plans`) is stored in the same groups as
``sample_row`` (index ``light * n_view + view`` of each measured direction
pair) with the ``condition_number`` it reached.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cgstore.btfstore.factorize.matrix import BTFMatrix
from cgstore.btfstore.factorize.merge import EigenModel, fit_model, merge, merge_tree
from cgstore.btfstore.synthesis.database import MaterialEntry
from cgstore.formats.errors import ParameterError, SchemaError, where
from cgstore.formats.progress import Progress, notify

from .patches import PatchGrid, extract_patches


@dataclass
class LinearModel:
    """A cluster's bases, one per coded channel.

    Attributes
    ----------
    cluster
        Class name.
    patch_size
        p (1 = ABRDFs).
    channels
        Coded channel names, e.g. ``["logY", "U/Y", "V/Y"]``.
    bases
        One :class:`~btfstore.factorize.merge.EigenModel` per channel; ``U`` is
        (n_light * n_view * p**2, k) with rows ``(light, view, py, px)``.
    training
        Names of the training materials.
    color_model
        Configuration of the range reduction (``None``: none).
    light_theta, light_phi, view_theta, view_phi
        The direction sampling of the rows [rad].
    sampling
        Name of the sampling.
    plan
        Optional :class:`btfstore.sparse.sampling_plans.Plan`.
    fit_stride
        Step between the origins of the training patches (``p``: no overlap).
    """

    cluster: str
    patch_size: int
    channels: list[str]
    bases: list[EigenModel]
    training: list[str]
    color_model: dict[str, Any] | None
    light_theta: np.ndarray
    light_phi: np.ndarray
    view_theta: np.ndarray
    view_phi: np.ndarray
    sampling: str = "custom"
    plan: Any = None
    fit_seconds: float = float("nan")
    extra: dict[str, Any] = field(default_factory=dict)
    fit_stride: int = 0

    def __post_init__(self) -> None:
        self.fit_stride = int(self.fit_stride or self.patch_size)

    @property
    def n_light(self) -> int:
        return int(self.light_theta.size)

    @property
    def n_view(self) -> int:
        return int(self.view_theta.size)

    @property
    def n_directions(self) -> int:
        """Direction pairs (light x view)."""
        return self.n_light * self.n_view

    @property
    def ranks(self) -> list[int]:
        return [int(b.S.size) for b in self.bases]

    def basis(self, channel: int | str = 0, rank: int | None = None) -> np.ndarray:
        """(n_directions * p**2, k) basis of a channel, the first ``rank`` vectors."""
        c = self.channels.index(channel) if isinstance(channel, str) else int(channel)
        U = self.bases[c].U
        return U if rank is None else U[:, :rank]

    def truncated(self, rank: int) -> LinearModel:
        """A copy keeping at most ``rank`` vectors per channel (no plan)."""
        from dataclasses import replace

        bases = [
            EigenModel(b.U[:, :rank], b.S[:rank], b.count, b.energy, b.mean) for b in self.bases
        ]
        return replace(self, bases=bases, plan=None)


def _aligned_ranges(
    ny: int, p: int, origins_per_block: int, stride: int | None = None
) -> list[tuple[int, int]]:
    """Texel-row blocks ``(y0, y1)`` holding whole rows of patches with origins ``0, s, 2s, ...``.

    Each block reads from its first patch-origin row to its last origin row
    plus ``p`` (consecutive blocks overlap by ``p - s`` rows when ``s < p``);
    texel rows past the last full patch are dropped.
    """
    s = int(stride or p)
    n_origins = (ny - p) // s + 1
    per = max(1, int(origins_per_block))
    return [(i * s, (min(n_origins, i + per) - 1) * s + p) for i in range(0, n_origins, per)]


def fit_patch_block(
    matrix: BTFMatrix | Any, y0: int, y1: int, p: int, q: int, stride: int | None = None
) -> EigenModel:
    """Eigenspace model (at most ``q`` components) of the patches of one block (stride ``s``)."""
    B = matrix.read(y0, y1)
    nl, nv, _, _, nx = matrix.shape5
    images = B.reshape(nl * nv, y1 - y0, nx)
    grid = PatchGrid(y1 - y0, nx, p, int(stride or p))
    cols = extract_patches(images, grid) if p > 1 else B
    return fit_model(cols, q)


class _Merge:
    def __init__(self, k: int) -> None:
        self.k = k

    def __call__(self, a: EigenModel, b: EigenModel) -> EigenModel:
        return merge(a, b, self.k)


def material_model(
    entry: MaterialEntry | tuple[str, str],
    channel: int,
    rank: int,
    *,
    patch_size: int = 1,
    fit_stride: int | None = None,
    color_model: dict[str, Any] | None = None,
    rows_per_block: int | None = None,
    oversample: int = 10,
    scheduler: Any = None,
    fit_bytes: int = 512 * 2**20,
) -> EigenModel:
    """Eigenspace model of one coded channel of one stored material (ABRDFs or p x p ABTFs).

    Parameters
    ----------
    entry
        The material (or ``(path, group)``): a ``btf`` or a ``btf_factors``
        store (decoded block by block, see :mod:`.sources`).
    channel
        Coded channel index (0 = log Y with ``yuv_log``).
    rank
        Components kept (capped by the rows and the number of columns).
    patch_size
        p.
    fit_stride
        Step between patch origins (default ``p``: without overlap, as the
        paper; ``1``: every patch, ``p**2`` times the columns).
    color_model
        Range reduction configuration (``None``: data as stored).
    rows_per_block
        Texel rows per block; for ABTFs a block holds as many patch columns
        as that many texel rows hold ABRDFs (``rows * s`` patch-origin rows).
        Default: blocks of about ``fit_bytes`` of float64 columns (a 32 x 32
        Dome I material is one block).
    oversample
        Extra components kept while merging blocks.
    scheduler
        ``None``, a ``distributed.Client`` or a runner.
    """
    from cgstore.btfstore.factorize.distributed import get_runner

    path, group = entry.ref if isinstance(entry, MaterialEntry) else entry
    from .sources import material_matrix

    matrix = material_matrix(path, group, channels=(channel,), color_model=color_model)
    nl, nv, _, ny, nx = matrix.shape5
    p = int(patch_size)
    if p > ny or p > nx:
        raise ParameterError(
            f"{where(path, group)}: patch size {p} exceeds the {ny} x {nx} texels of the material"
        )
    s = int(fit_stride or p)
    if not 1 <= s <= p:
        raise ParameterError(f"fit stride {s} must lie in 1 ... p = {p}")
    if rows_per_block:
        # a row of patch origins holds about nx / s patch columns: as many columns as
        # `rows_per_block` texel rows hold ABRDFs
        per = max(1, int(rows_per_block) * s) if p > 1 else int(rows_per_block)
    else:
        # blocks of about fit_bytes of float64 columns: fewer, larger blocks mean fewer
        # merges, and every merge of these tall models costs O(rows k^2) whatever its width
        cols_per_row = nx if p == 1 else (nx - p) // s + 1
        per = max(1, int(fit_bytes) // (8 * nl * nv * p * p * cols_per_row))
    ranges = _aligned_ranges(ny, p, per, s)
    q = int(rank + max(oversample, 0))
    model = get_runner(scheduler).map_tree(fit_patch_block, _Merge(q), matrix, ranges, p, q, s)
    k = min(rank, model.S.size)
    return EigenModel(model.U[:, :k], model.S[:k], model.count, model.energy)


def _check_same_sampling(entries: Sequence[MaterialEntry]) -> dict[str, Any]:
    from cgstore.formats import store

    ref: dict[str, Any] | None = None
    for e in entries:
        ds = store.open_dataset(e.path, e.group)
        try:
            info = {
                k: np.asarray(ds[k].values, np.float64)
                for k in ("light_theta", "light_phi", "view_theta", "view_phi")
            }
            info["sampling"] = str(ds.attrs.get("sampling", "custom"))
            info["channel"] = [str(c) for c in ds["channel"].values]
            info["color_space"] = str(ds.attrs.get("color_space"))
            info["texels"] = (int(ds.sizes["y"]), int(ds.sizes["x"]))
        finally:
            ds.close()
        if ref is None:
            ref = info
            continue
        for k in ("light_theta", "light_phi", "view_theta", "view_phi"):
            if ref[k].shape != info[k].shape or not np.allclose(ref[k], info[k], atol=1e-6):
                raise ParameterError(
                    f"{where(e.path, e.group, k)}: direction sampling differs from the first "
                    f"material's ({ref[k].size} vs {info[k].size} directions); a cluster needs "
                    "one sampling"
                )
    if ref is None:
        raise ParameterError("no materials to fit")
    return ref


def fit_cluster(
    entries: Sequence[MaterialEntry],
    *,
    patch_size: int = 1,
    fit_stride: int | None = None,
    rank: int = 2048,
    material_ranks: Sequence[int] = (200, 100, 100),
    color_model: str | dict[str, Any] | None = "yuv_log",
    cluster: str | None = None,
    rows_per_block: int | None = None,
    scheduler: Any = None,
    progress: Progress | None = None,
) -> LinearModel:
    """Fit a cluster's bases: per-material models per channel, merged per cluster.

    Parameters
    ----------
    entries
        Training materials (one sampling).
    patch_size
        p of the ABTFs (1: ABRDFs; the paper uses 3).
    fit_stride
        Step between training patch origins (default p, no overlap, as the
        paper; smaller for crops with fewer patches than ``material_ranks``).
    rank
        Vectors of each cluster basis (paper: 2048); capped by the data.
    material_ranks
        Per-material components of each coded channel (paper: 200, 100, 100);
        one value applies to every channel.
    color_model
        Range reduction applied to linear RGB data (paper: ``"yuv_log"``);
        ignored for data already range-reduced.
    cluster
        Name (default: the label of the first entry).
    progress
        Optional :class:`~formats.progress.Progress`: an event per fitted
        material and channel (``advance`` 1).

    Returns
    -------
    LinearModel

    Examples
    --------
    >>> import tempfile
    >>> from cgstore.btfstore.synthesis.database import generate_database
    >>> from cgstore.btfstore.sampling import dome1
    >>> s = dome1().subset([0, 10, 40, 90])
    >>> db = generate_database(os.path.join(tempfile.mkdtemp(), "d.h5"), ["wood"], 2, s, s, size=6)
    >>> m = fit_cluster(db.entries, patch_size=3, rank=6, material_ranks=[4])
    >>> m.channels, m.basis(0).shape
    (['logY', 'U/Y', 'V/Y'], (144, 6))
    """
    import time

    from cgstore.formats.color_models import color_model_from_config, get_color_model

    if not entries:
        raise ParameterError("fit_cluster: no training materials")
    t0 = time.perf_counter()
    info = _check_same_sampling(entries)
    config = None
    if color_model is not None and info["color_space"] == "linear_rgb":
        model = (
            get_color_model(color_model)
            if isinstance(color_model, str)
            else color_model_from_config(color_model)
        )
        if model.name != "rgb":
            config = model.config()
    nc = len(info["channel"])
    names = model.coded_names(info["channel"]) if config else list(info["channel"])
    ranks = list(material_ranks)
    if len(ranks) == 1:
        ranks = ranks * nc
    if len(ranks) != nc:
        raise ParameterError(f"{len(ranks)} material ranks given for {nc} channels")
    bases = []
    for c in range(nc):
        models = []
        for e in entries:
            models.append(
                material_model(
                    e,
                    c,
                    int(ranks[c]),
                    patch_size=patch_size,
                    fit_stride=fit_stride,
                    color_model=config,
                    rows_per_block=rows_per_block,
                    scheduler=scheduler,
                )
            )
            message = f"{names[c]}: {e.name} rank {models[-1].S.size}"
            notify(progress, message, advance=1, total=nc * len(entries))
        merged = merge_tree(models, int(rank))
        bases.append(merged)
    return LinearModel(
        cluster=str(cluster or entries[0].label),
        patch_size=int(patch_size),
        channels=[str(n) for n in names],
        bases=bases,
        training=[e.name for e in entries],
        color_model=config,
        light_theta=info["light_theta"],
        light_phi=info["light_phi"],
        view_theta=info["view_theta"],
        view_phi=info["view_phi"],
        sampling=info["sampling"],
        fit_seconds=time.perf_counter() - t0,
        fit_stride=int(fit_stride or patch_size),
    )


def _safe(name: str) -> str:
    return name.replace("/", "_").replace(" ", "_")


def basis_datasets(model: LinearModel, prefix: str | None = None) -> dict[str, Any]:
    """``{group: btf_basis dataset}`` of a model (one group per channel)."""
    from cgstore.formats.schemas import btf_basis

    prefix = prefix or f"btf_basis/{_safe(model.cluster)}"
    out = {}
    plan = model.plan
    space = "yuv_log" if model.color_model is None else _space(model.color_model)
    for c, (name, b) in enumerate(zip(model.channels, model.bases, strict=True)):
        attrs: dict[str, Any] = {
            "cluster": model.cluster,
            "sampling": model.sampling,
            "channel": name,
            "channel_index": c,
            "rank": int(b.S.size),
            "n_light": model.n_light,
            "n_view": model.n_view,
            "light_theta": model.light_theta,
            "light_phi": model.light_phi,
            "view_theta": model.view_theta,
            "view_phi": model.view_phi,
            "data_energy": float(b.energy),
            "data_columns": int(b.count),
            "fit_stride": int(model.fit_stride),
        }
        if model.color_model is not None:
            attrs["color_model"] = json.dumps(model.color_model)
        sample_row = None
        if plan is not None:
            sample_row = plan.direction_index(model.n_view)
            attrs.update(plan.attributes(c))
        out[f"{prefix}/{_safe(name)}"] = btf_basis.from_numpy(
            np.asarray(b.U, np.float32),
            b.S,
            list(model.training),
            patch_size=model.patch_size,
            color_space=space,
            sample_row=sample_row,
            **attrs,
        )
    return out


def _space(config: dict[str, Any]) -> str:
    from cgstore.formats.color_models import color_model_from_config

    return color_model_from_config(config).color_space


def write_model(
    path: str | os.PathLike,
    model: LinearModel,
    *,
    prefix: str | None = None,
    overwrite: bool = False,
) -> list[str]:
    """Write a model's ``btf_basis`` groups into a new or existing store.

    ``overwrite`` replaces those groups where the store holds them (other
    groups are kept); without it an existing group is an error.
    """
    from cgstore.formats import store

    if_exists = "replace_group" if overwrite else "fail"
    return store.write_datasets(path, basis_datasets(model, prefix), if_exists=if_exists)


def model_groups(path: str | os.PathLike) -> dict[str, list[str]]:
    """``{cluster prefix: [channel groups in channel order]}`` of the bases in a store."""
    from cgstore.formats import storage, store

    out: dict[str, list[tuple[int, str]]] = {}
    with storage.open_store(path) as f:  # HDF5 or Zarr
        for info in store.list_datasets(path):
            if info.kind != "btf_basis":
                continue
            idx = int(np.asarray(f[info.group].attrs.get("channel_index", 0)).item())
            out.setdefault(info.group.rsplit("/", 1)[0], []).append((idx, info.group))
    return {k: [g for _, g in sorted(v)] for k, v in out.items()}


def _no_basis_hint(path: str | os.PathLike) -> str:
    from cgstore.formats import store

    found = [i for i in store.list_datasets(path) if i.kind in ("btf", "btf_factors")]
    if found:
        return (
            f"; it holds the material {found[0].group} ({found[0].kind}): fit a basis with "
            f"`cgstore btf fit-basis {os.fspath(path)} --cluster NAME --unlabelled -o BASIS.h5`"
        )
    return "; fit one with `cgstore btf fit-basis`"


def read_model(path: str | os.PathLike, prefix: str | None = None) -> LinearModel:
    """Read a model written by :func:`write_model` (and its plan, if stored).

    Parameters
    ----------
    path
        Store file.
    prefix
        Group prefix, e.g. ``btf_basis/leather``; ``None``: the store's only model.

    Raises
    ------
    ParameterError
        No or several models and no ``prefix``, or no model under ``prefix``.
    SchemaError
        A group lacks the attributes written by :func:`write_model`.
    """
    from cgstore.formats import store

    from .sampling_plans import Plan

    groups = model_groups(path)
    if not groups:
        raise ParameterError(f"{path}: holds no basis (btf_basis){_no_basis_hint(path)}")
    if prefix is None:
        if len(groups) != 1:
            raise ParameterError(
                f"{path}: holds {len(groups)} bases ({', '.join(groups) or 'none'}); "
                "choose one with --group/prefix"
            )
        prefix = next(iter(groups))
    prefix = "/" + prefix.strip("/")
    if prefix not in groups:
        if prefix in {g for gs in groups.values() for g in gs}:
            groups = {prefix: [prefix]}
        else:
            raise ParameterError(f"{path}: no basis under {prefix!r}; found {', '.join(groups)}")
    bases, names = [], []
    attrs: dict[str, Any] = {}
    training: list[str] = []
    sample_row = None
    plan_attrs: list[dict[str, Any]] = []
    for g in groups[prefix]:
        ds = store.open_dataset(path, g)
        try:
            a = dict(ds.attrs)
            for key in ("n_light", "light_theta", "view_theta"):
                if key not in a:
                    raise SchemaError(
                        f"{where(path, g)}: attribute {key!r} missing; the basis was not "
                        "written by btfstore.sparse.linear_models "
                        "(fit it with `cgstore btf fit-basis`)"
                    )
            U = np.asarray(ds["basis"].values, np.float64)
            S = np.asarray(ds["singular_values"].values, np.float64)
            bases.append(
                EigenModel(U, S, int(a.get("data_columns", 0)), float(a.get("data_energy", 0)))
            )
            names.append(str(a.get("channel", f"c{len(names)}")))
            training = [str(t) for t in ds["training_material"].values]
            if "sample_row" in ds:
                sample_row = np.asarray(ds["sample_row"].values, np.int64)
                plan_attrs.append(a)
            attrs = a
        finally:
            ds.close()
    model = LinearModel(
        cluster=str(attrs.get("cluster", prefix.rsplit("/", 1)[-1])),
        patch_size=int(attrs["patch_size"]),
        fit_stride=int(attrs.get("fit_stride", 0)),
        channels=names,
        bases=bases,
        training=training,
        color_model=json.loads(attrs["color_model"]) if "color_model" in attrs else None,
        light_theta=np.atleast_1d(np.asarray(attrs["light_theta"], np.float64)),
        light_phi=np.atleast_1d(np.asarray(attrs["light_phi"], np.float64)),
        view_theta=np.atleast_1d(np.asarray(attrs["view_theta"], np.float64)),
        view_phi=np.atleast_1d(np.asarray(attrs["view_phi"], np.float64)),
        sampling=str(attrs.get("sampling", "custom")),
    )
    if sample_row is not None:
        model.plan = Plan.from_attributes(sample_row, model.n_view, plan_attrs)
    return model

"""The paper's model-fitting pipeline: per-material EM-PCA, merged per cluster, then globally.

Den Brok et al. (sec. 4.1) fit a truncated SVD per material and channel
(200 eigen-ABRDFs for log Y, 100 each for U/Y and V/Y) with EM-PCA, and merge
those eigenspaces hierarchically: first per cluster of similar materials,
then over all clusters, into a basis of eigen-ABRDFs (their 2048). Each step
here is a library call; the merged bases are ``btf_basis`` datasets.

A per-material model is an :class:`~btfstore.merge.EigenModel` of all its
texels (``count`` = texels, ``energy`` = squared norm), so merging weights
materials by their data exactly as an SVD of the concatenated matrices would.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .compress import PAPER_RANKS, fit_group
from .matrix import BTFMatrix
from .merge import EigenModel, merge_tree

MaterialRef = tuple[str | os.PathLike, str]


def material_model(
    path: str | os.PathLike,
    group: str,
    channel: int,
    rank: int,
    *,
    color_model: dict[str, Any] | str | None = "yuv_log",
    method: str = "empca",
    scheduler: Any = None,
    rows_per_block: int | None = None,
    **options: Any,
) -> EigenModel:
    """Eigenspace model of one channel (after range reduction) of one stored material.

    Parameters
    ----------
    path, group
        Store and ``btf`` group of the material.
    channel
        Index of the coded channel (0 = log Y for ``yuv_log``).
    rank
        Components kept.
    color_model
        Range reduction (name or configuration; ``None``: data as stored).
    method
        ``"empca"`` or ``"merge"``.
    """
    from cgstore.formats.color_models import get_color_model

    config = get_color_model(color_model).config() if isinstance(color_model, str) else color_model
    matrix = BTFMatrix(
        os.fspath(path),
        group,
        channels=(channel,),
        color_model=config,
        rows_per_block=rows_per_block,
    )
    if method == "empca":
        options.setdefault("compute_v", False)
        from .empca import empca

        res = empca(matrix, rank, scheduler=scheduler, **options)
    else:
        res = fit_group(matrix, rank, method, scheduler=scheduler, **options)
    return EigenModel(res.U, res.S, matrix.shape[1], float(res.squared_norm))


@dataclass
class DatabaseBases:
    """Bases of a material database, per coded channel.

    Attributes
    ----------
    channels
        Names of the coded channels, e.g. ``["logY", "U/Y", "V/Y"]``.
    clusters
        ``clusters[channel][cluster]`` = the merged model of that cluster.
    merged
        ``merged[channel]`` = the global model over all clusters.
    materials
        ``materials[cluster]`` = names of its training materials.
    """

    channels: list[str]
    clusters: dict[str, dict[str, EigenModel]] = field(default_factory=dict)
    merged: dict[str, EigenModel] = field(default_factory=dict)
    materials: dict[str, list[str]] = field(default_factory=dict)


def fit_database(
    clusters: Mapping[str, Sequence[MaterialRef]],
    *,
    ranks: Sequence[int] = PAPER_RANKS,
    cluster_rank: int | None = None,
    global_rank: int = 2048,
    color_model: str = "yuv_log",
    channel_names: Sequence[str] = ("logY", "U/Y", "V/Y"),
    method: str = "empca",
    scheduler: Any = None,
    **options: Any,
) -> DatabaseBases:
    """Per-material models per channel, merged per cluster, then globally.

    Parameters
    ----------
    clusters
        Cluster name -> list of ``(path, group)`` of its materials.
    ranks
        Per-material rank of each coded channel (paper: 200, 100, 100).
    cluster_rank
        Components kept per cluster (default: the sum of the material ranks,
        capped by the rows — nothing is lost in the merge).
    global_rank
        Components of the global basis (paper: 2048).
    """
    from cgstore.formats.color_models import get_color_model

    config = get_color_model(color_model).config()
    out = DatabaseBases(list(channel_names))
    for c, name in enumerate(channel_names):
        out.clusters[name] = {}
        for cluster, refs in clusters.items():
            models = [
                material_model(
                    p,
                    g,
                    c,
                    ranks[c],
                    color_model=config,
                    method=method,
                    scheduler=scheduler,
                    **options,
                )
                for p, g in refs
            ]
            k = cluster_rank or sum(m.S.size for m in models)
            out.clusters[name][cluster] = merge_tree(models, k)
            out.materials[cluster] = [f"{os.fspath(p)}:{g}" for p, g in refs]
        out.merged[name] = merge_tree(list(out.clusters[name].values()), global_rank)
    return out


def basis_dataset(
    model: EigenModel,
    training_materials: Sequence[str],
    *,
    color_space: str = "yuv_log",
    cluster: str | None = None,
    channel: str | None = None,
    sampling: str | None = None,
) -> Any:
    """A validated ``btf_basis`` dataset of a model (uncentred unless it has a mean)."""
    from cgstore.formats.schemas import btf_basis

    attrs: dict[str, Any] = {}
    if cluster is not None:
        attrs["cluster"] = cluster
    if sampling is not None:
        attrs["sampling"] = sampling
    if channel is not None:
        attrs["channel"] = channel
    return btf_basis.from_numpy(
        np.asarray(model.U, np.float32),
        model.S,
        list(training_materials),
        color_space=color_space,
        mean=None if model.mean is None else np.asarray(model.mean, np.float32),
        **attrs,
    )


def write_bases(path: str | os.PathLike, bases: DatabaseBases, *, overwrite: bool = False) -> list:
    """Write every cluster and global basis as ``btf_basis/<cluster>/<channel>`` groups."""
    from cgstore.formats import store

    def safe(name: str) -> str:
        return name.replace("/", "_")

    groups = []
    all_materials = [m for ms in bases.materials.values() for m in ms]
    with store.create(path, overwrite=overwrite) as st:
        for ch in bases.channels:
            for cluster, model in bases.clusters[ch].items():
                g = f"btf_basis/{safe(cluster)}/{safe(ch)}"
                st.write_dataset(
                    g, basis_dataset(model, bases.materials[cluster], cluster=cluster, channel=ch)
                )
                groups.append(g)
            g = f"btf_basis/global/{safe(ch)}"
            st.write_dataset(g, basis_dataset(bases.merged[ch], all_materials, channel=ch))
            groups.append(g)
    return groups

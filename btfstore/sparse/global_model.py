"""The global model: cluster bases merged over all clusters (Den Brok et al., sec. 4.1).

The paper fits per-material eigenspaces, merges them per cluster of similar
materials (:func:`~btfstore.sparse.linear_models.fit_cluster`) and then over
all clusters into one global basis, for materials of no known cluster. The
merge is the same eigenspace merge (:func:`btfstore.factorize.merge.merge_tree`);
each cluster model carries its data's column count and energy, so the
global basis weights clusters by their data exactly as an SVD of every
training material's columns would.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from cgstore.btfstore.factorize.merge import merge_tree
from cgstore.formats.errors import ParameterError

from .linear_models import LinearModel


def _check_compatible(models: Sequence[LinearModel]) -> None:
    first = models[0]
    for m in models[1:]:
        for what, a, b in (
            ("channels", first.channels, m.channels),
            ("patch size", first.patch_size, m.patch_size),
            ("colour model", first.color_model, m.color_model),
            ("direction count", first.n_directions, m.n_directions),
        ):
            if a != b:
                raise ParameterError(
                    f"global_model: cluster {m.cluster!r} has {what} {b!r}, cluster "
                    f"{first.cluster!r} has {a!r}; the global model merges one sampling"
                )
        for key in ("light_theta", "light_phi", "view_theta", "view_phi"):
            if not np.allclose(getattr(first, key), getattr(m, key), atol=1e-6):
                raise ParameterError(
                    f"global_model: cluster {m.cluster!r} has other {key} than cluster "
                    f"{first.cluster!r}; the global model merges one sampling"
                )


def global_model(
    models: Sequence[LinearModel], rank: int = 2048, *, cluster: str = "global"
) -> LinearModel:
    """Merge cluster models into the global model (one basis per coded channel).

    Parameters
    ----------
    models
        Cluster models of one direction sampling, patch size and colour model.
    rank
        Vectors kept per channel (paper: 2048); capped by the data.
    cluster
        Name of the result (its groups are ``btf_basis/<cluster>/<channel>``).

    Returns
    -------
    LinearModel
        No plan; training materials are every cluster's, in order.

    Raises
    ------
    ParameterError
        No models, ``rank < 1``, or models that do not share a sampling.
    """
    if not models:
        raise ParameterError("global_model: no cluster models to merge")
    if int(rank) < 1:
        raise ParameterError(f"global_model: rank must be >= 1, got {rank}")
    _check_compatible(models)
    first = models[0]
    bases = [
        merge_tree([m.bases[c] for m in models], int(rank)) for c in range(len(first.channels))
    ]
    return LinearModel(
        cluster=cluster,
        patch_size=first.patch_size,
        channels=list(first.channels),
        bases=bases,
        training=[t for m in models for t in m.training],
        color_model=first.color_model,
        light_theta=first.light_theta,
        light_phi=first.light_phi,
        view_theta=first.view_theta,
        view_phi=first.view_phi,
        sampling=first.sampling,
        fit_stride=first.fit_stride,
    )


def stored_cluster_models(paths: Sequence[str]) -> list[LinearModel]:
    """Every basis stored in the given stores (each cluster prefix once, plans dropped).

    Raises
    ------
    ParameterError
        A store holds no basis (the message says how to fit one).
    """
    from .linear_models import model_groups, read_model

    models = []
    for path in paths:
        prefixes = list(model_groups(path))
        if not prefixes:
            read_model(path)  # raises the no-basis error with its hint
        for prefix in prefixes:
            model = read_model(path, prefix)
            model.plan = None
            models.append(model)
    return models

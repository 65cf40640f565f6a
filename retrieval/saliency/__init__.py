"""Saliency models and their registry: an RGB image in, an (H, W) map in [0, 1] out.

* :mod:`~cgstore.retrieval.saliency.gbvs`: Graph-Based Visual Saliency (default);
* :mod:`~cgstore.retrieval.saliency.spectral`: spectral residual (fast comparison).

The registry lives here, above the models, so that :mod:`..weights` (which the
models use to normalise their maps) never imports a model.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cgstore.formats.errors import ParameterError

#: Registered model names (and aliases) -> (module, function).
MODELS: dict[str, tuple[str, str]] = {
    "gbvs": ("gbvs", "gbvs_saliency"),
    "spectral": ("spectral", "spectral_residual_saliency"),
    "spectral_residual": ("spectral", "spectral_residual_saliency"),
}


def saliency_model(name: str) -> Callable[[np.ndarray], np.ndarray]:
    """The saliency function called ``name`` (``"gbvs"`` or ``"spectral"``).

    Raises
    ------
    ParameterError
        ``name`` is not a registered model.

    Examples
    --------
    >>> saliency_model("spectral").__name__
    'spectral_residual_saliency'
    """
    if name not in MODELS:
        raise ParameterError(f"unknown saliency model {name!r}; expected 'gbvs' or 'spectral'")
    from importlib import import_module

    module, func = MODELS[name]
    return getattr(import_module(f"{__name__}.{module}"), func)

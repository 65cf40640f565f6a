"""The ``Examples`` blocks of the retrieval modules run and pass."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "retrieval.imageio",
    "retrieval.weights",
    "retrieval.saliency_gbvs",
    "retrieval.saliency_spectral",
    "retrieval.fhog",
    "retrieval.gist",
    "retrieval.sift_pyramid",
    "retrieval.similarity",
    "retrieval.search",
    "retrieval.kernels",
    "retrieval.evaluate",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no Examples"
    assert result.failed == 0

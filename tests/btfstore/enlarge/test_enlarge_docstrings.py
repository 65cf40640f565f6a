"""Run the ``Examples`` blocks of the enlargement modules."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "btfstore.enlarge",
    "btfstore.enlarge_inputs",
    "btfstore.enlarge_error",
    "btfstore.enlarge_constraints",
    "btfstore.patch_search",
    "btfstore.texture_optimisation",
    "btfstore.statistical_synthesis",
    "btfstore.constrained_qp",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0

"""Run the ``Examples`` blocks of the sparse-reconstruction modules."""

import doctest
import importlib

import pytest

MODULES = [
    "btfstore.database",
    "btfstore.patches",
    "btfstore.linear_models",
    "btfstore.sampling_plans",
    "btfstore.sparse_solve",
    "btfstore.sparse_errors",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0

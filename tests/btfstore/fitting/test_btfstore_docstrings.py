"""Run the ``Examples`` blocks of btfstore's public docstrings."""

import doctest
import importlib

import pytest

MODULES = [
    "btfstore.sampling",
    "btfstore.materials",
    "btfstore.generator",
    "btfstore.empca",
    "btfstore.merge",
    "btfstore.compress",
    "btfstore.preview",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0

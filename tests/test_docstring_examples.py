"""Run the ``Examples`` blocks of the foundation's public docstrings."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "formats.errors",
    "formats.compression",
    "formats.blocks",
    "formats.store",
    "formats.schemas",
    "formats.schemas.btf",
    "formats.schemas.btf_factors",
    "formats.schemas.btf_basis",
    "formats.schemas.particles",
    "formats.schemas.gaze",
    "formats.schemas.descriptors",
    "formats.schemas._docs",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0

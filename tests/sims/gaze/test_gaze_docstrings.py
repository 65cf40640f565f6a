"""Run the ``Examples`` blocks of the gaze modules' docstrings."""

from __future__ import annotations

import doctest
import importlib

import pytest
from gaze_sim_helpers import ROOT  # noqa: F401  (puts the repository first on sys.path)

MODULES = [
    "formats.readers.c3d",
    "formats.readers.gaze_csv",
    "sims.gaze.model",
    "sims.gaze.signals",
    "sims.gaze.fit",
    "sims.gaze.pipeline",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0

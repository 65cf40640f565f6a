"""The Examples blocks of the SPH modules and the ParaView exporter run as tests."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "sims.sph.kernels",
    "sims.sph.grid",
    "sims.sph.phase",
    "sims.sph.boundary",
    "sims.sph.timestep",
    "sims.sph.scenes",
    "sims.sph.run",
    "sims.sph.analytics",
    "formats.paraview",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0

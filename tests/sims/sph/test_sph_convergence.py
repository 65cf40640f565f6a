"""The hydrostatic error falls with the spacing (benchmarks/sph_convergence.py at coarse sizes)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[3] / "benchmarks" / "sph_convergence.py"


@pytest.fixture(scope="module")
def conv():
    spec = importlib.util.spec_from_file_location("sph_convergence", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # puts benchmarks/ on sys.path for sph_validation
    return mod


def test_observed_order_of_a_known_power_law(conv):
    assert conv.observed_order([0.1, 0.05], [0.3, 0.3 / 2**1.5]) == pytest.approx(1.5)
    assert math.isnan(conv.observed_order([0.1, 0.05], [0.0, 0.1]))  # one usable point


def test_hydrostatic_error_converges_at_coarse_spacings(conv):
    # measured at a fixed time from the lattice start it grew, 4.6 % -> 6.5 % (issue 17)
    spacings = [0.01, 0.005]
    errs = [conv.hydrostatic_error(dx) for dx in spacings]
    assert errs[1] < errs[0] < 0.06
    assert conv.observed_order(spacings, errs) > 0.8

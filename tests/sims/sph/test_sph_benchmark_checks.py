"""benchmarks/sph_throughput.py refuses a peer row whose setup is not the stated one."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[3] / "benchmarks" / "sph_throughput.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("sph_throughput", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_peer_setup_checks(bench):
    ours = {"fluid": 59_582, "boundary": 68_108}
    ok = {"fluid": 59_582, "boundary": 68_416, "steps": 100}  # 1.9 per dx^2 of the tank
    assert bench.setup_problems(ours, ok, 100, 31) == []
    # the row of issue 17: a missing tank model, SPlisHSPlasH ran without walls
    no_tank = {**ok, "boundary": 0}
    assert "tank was not loaded" in bench.setup_problems(ours, no_tank, 100, 31)[0]
    fewer = {**ok, "fluid": 54_900}  # its own block sampling (1 dx from the walls)
    assert "more than 2 % apart" in bench.setup_problems(ours, fewer, 100, 31)[0]
    assert "101 timed steps" in bench.setup_problems(ours, {**ok, "steps": 101}, 100, 31)[0]
    assert bench.setup_problems(ours, {"error": "rc 1: boom"}, 100, 31) == ["rc 1: boom"]


def test_tank_model_comes_from_the_installed_package(bench):
    try:
        path = bench.splash_box_model()
    except FileNotFoundError as exc:  # pysplishsplash is in the [bench] extra only
        assert "pysplishsplash" in str(exc)
    else:
        assert path.name == "UnitBox.obj" and path.is_file()

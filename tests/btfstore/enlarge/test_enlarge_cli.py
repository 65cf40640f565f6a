"""``enlarge`` click command (attached to ``cgstore btf``), run in process."""

from __future__ import annotations

import numpy as np
from cgstore.formats.errors import ParameterError
from cgstore.tools.btf_enlarge import commands, enlarge
from click.testing import CliRunner


def test_enlarge_command_writes_factors_and_reports_progress(wood_store, tmp_path):
    from cgstore.formats.btf_decode import decode_factors

    out = tmp_path / "out.h5"
    runner = CliRunner()
    result = runner.invoke(
        enlarge,
        [
            wood_store,
            str(out),
            "--sample-region",
            "0,0,16,16",
            "--constraints",
            "mean",
            "--rank",
            "12",
            "--progress",
            "--max-iter",
            "3",
            "--qp-iter",
            "2",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "texture optimisation level 1" in result.output  # stderr is mixed in by CliRunner
    assert "wrote" in result.output and "mean" in result.output
    assert "synthesis + QP iteration 2" in result.output
    values = decode_factors(out, "btf_factors/wood_enlarged_mean", lights=[0], views=[0])
    assert values.shape == (1, 1, 3, 16, 32) and np.isfinite(values).all()
    assert commands == [enlarge]


def test_enlarge_command_rejects_a_region_outside_the_store(wood_store, tmp_path):
    result = CliRunner().invoke(
        enlarge, [wood_store, str(tmp_path / "o.h5"), "--sample-region", "30,0,16,16"]
    )
    assert result.exit_code != 0
    assert isinstance(result.exception, ParameterError)
    assert "sample region x0,y0,w,h=30,0,16,16 lies outside the texture" in str(result.exception)
    assert not (tmp_path / "o.h5").exists()

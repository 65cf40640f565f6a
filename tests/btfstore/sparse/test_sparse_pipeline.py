"""README's sparse pipeline, command by command: Bonn DFMF files -> basis -> dome plan -> factors.

The commands are read from README.md (the block after ``<!-- sparse-pipeline -->``) and run
in-process through the ``cgstore`` root group, so the README example is what this test runs.
"""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
from cgstore.tools.cli import cli
from click.testing import CliRunner

README = Path(__file__).resolve().parents[3] / "README.md"


def readme_commands() -> list[list[str]]:
    text = README.read_text(encoding="utf-8").split("<!-- sparse-pipeline -->", 1)[1]
    block = text.split("```bash\n", 1)[1].split("```", 1)[0]
    return [shlex.split(line)[1:] for line in block.splitlines() if line.startswith("cgstore ")]


def test_readme_pipeline_from_dfmf_files_to_reconstructed_factors(tmp_path, monkeypatch):
    from cgstore.btfstore.sparse.accuracy import model_projection_error
    from cgstore.btfstore.sparse.linear_models import read_model
    from cgstore.formats import store
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.factor_blocks import read_rows, stored_btf

    commands = readme_commands()
    assert [c[:2] for c in commands[-3:]] == [
        ["btf", "fit-basis"],
        ["btf", "plan"],
        ["btf", "reconstruct"],
    ]
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    for args in commands:
        r = runner.invoke(cli, args, catch_exceptions=False)
        assert r.exit_code == 0, (args, r.output)
    # the DFMF files are Bonn files, their conversions btf_factors stores
    assert (tmp_path / "m4.btf").read_bytes()[:10] == b"!DFMF08FCR"
    assert [i.kind for i in store.list_datasets(tmp_path / "d4.h5")] == ["btf_factors"]
    # fit-basis on three stored materials; a dome plan of whole lights (every view each)
    model = read_model(tmp_path / "basis.h5")
    assert len(model.training) == 3 and model.ranks == [40, 40, 40]
    plan = model.plan
    assert (plan.device, plan.unit, plan.shots, plan.n_samples) == ("dome", "light", 2, 302)
    for li in np.unique(plan.light):
        assert sorted(plan.view[plan.light == li].tolist()) == list(range(151))
    d = plan.direction_index(model.n_view)
    np.testing.assert_allclose(
        plan.kappa, [np.linalg.cond(model.basis(c)[d]) for c in range(3)], rtol=1e-6
    )
    # reconstructed factors of the measured material: log Y error at least the projection
    # error (least squares in span U cannot beat the orthogonal projection), and within 3x of
    # it (1.8x here: 3 generated training materials generalise only so far)
    rec = stored_btf(tmp_path / "rec.h5")
    truth = stored_btf(tmp_path / "d4.h5")
    assert rec.kind == "btf_factors" and rec.shape == truth.shape == (151, 151, 3, 8, 8)
    yuv = get_color_model("yuv_log").config()
    got = read_rows(rec, 0, 8, color_model=yuv, channels=[0])
    want = read_rows(truth, 0, 8, color_model=yuv, channels=[0])
    err = np.linalg.norm(got - want) / np.linalg.norm(want)
    proj = model_projection_error(model, tmp_path / "d4.h5", "/btf/m4")
    assert proj <= err < 3 * proj, (proj, err)

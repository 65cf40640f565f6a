"""``fit-basis``, ``plan``, ``reconstruct`` in-process through click."""

from __future__ import annotations

import json

import click
import numpy as np
import pytest
from cgstore.formats import store
from cgstore.formats.errors import NumericalError, ParameterError
from cgstore.tools.btf_sparse import commands
from click.testing import CliRunner


@pytest.fixture()
def cli():
    group = click.Group("btf")
    for cmd in commands:
        group.add_command(cmd)
    runner = CliRunner()

    def run(*args):
        return runner.invoke(group, [str(a) for a in args], catch_exceptions=True)

    return run


def test_fit_plan_reconstruct(cli, tiny_db, tmp_path):
    db = tiny_db.entries[0].path
    basis = tmp_path / "basis.h5"
    r = cli(
        "fit-basis",
        db,
        "--cluster",
        "leather",
        "--patch",
        3,
        "--rank",
        8,
        "--material-ranks",
        "4",
        "--holdout",
        1,
        "-o",
        basis,
        "--json",
    )
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["ranks"] == [8, 8, 8] and len(info["training_materials"]) == 2

    r = cli("plan", basis, "--samples", 12, "--steps", 100, "--export-angles", tmp_path / "a.csv")
    assert r.exit_code == 0, r.output
    assert "kappa(M U) logY" in r.output and "steps" in r.output
    assert len((tmp_path / "a.csv").read_text().splitlines()) == 13

    r = cli("plan", basis, "--device", "pmap7", "-o", tmp_path / "pmap.h5", "--json")
    assert r.exit_code == 0, r.output
    pm = json.loads(r.output)
    assert pm["device"] == "pmap7" and pm["samples"] == pm["shots"] > 0

    test_entry = tiny_db.split(1)[1].cluster("leather")[0]
    out = tmp_path / "rec.h5"
    r = cli(
        "reconstruct",
        basis,
        basis,
        test_entry.path,
        out,
        "--measurement-group",
        test_entry.group,
        "--json",
    )
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert rep["samples"] == 12 and rep["patch_size"] == 3 and len(rep["kappa"]) == 3
    ds = store.open_dataset(out, rep["group"])
    assert ds.reflectance.shape == (10, 10, 3, 8, 8)
    assert np.isfinite(ds.reflectance.values).all()
    ds.close()

    r = cli(
        "reconstruct",
        basis,
        tmp_path / "pmap.h5",
        test_entry.path,
        tmp_path / "f.h5",
        "--measurement-group",
        test_entry.group,
        "--output",
        "btf_factors",
    )
    assert r.exit_code == 0, r.output
    assert "btf_factors/reconstructed" in r.output


def test_errors(cli, tiny_db, tmp_path):
    db = tiny_db.entries[0].path
    basis = tmp_path / "b.h5"
    assert (
        cli(
            "fit-basis",
            db,
            "--cluster",
            "leather",
            "--rank",
            30,
            "--material-ranks",
            15,
            "-o",
            basis,
        ).exit_code
        == 0
    )
    r = cli("plan", basis, "--samples", 20)
    assert isinstance(r.exception, ParameterError)
    assert "minimum is ceil(30 / 1^2) = 30 samples" in str(r.exception)
    r = cli("fit-basis", db, "--cluster", "metal", "-o", tmp_path / "m.h5")
    assert isinstance(r.exception, ParameterError) and "no material of class 'metal'" in str(
        r.exception
    )
    r = cli(
        "reconstruct",
        basis,
        basis,
        db,
        tmp_path / "x.h5",
        "--measurement-group",
        tiny_db.entries[0].group,
    )
    assert isinstance(r.exception, ParameterError) and "holds no sampling plan" in str(r.exception)
    # a plan with too high kappa for the demanded limit is refused, not solved
    assert cli("plan", basis, "--samples", 30, "--steps", 5).exit_code == 0
    r = cli(
        "reconstruct",
        basis,
        basis,
        db,
        tmp_path / "x.h5",
        "--measurement-group",
        tiny_db.entries[0].group,
        "--max-kappa",
        1.0,
    )
    assert isinstance(r.exception, NumericalError) and "exceeds" in str(r.exception)


def test_merge_basis_is_the_global_model_of_the_cluster_bases(cli, tiny_db, tmp_path):
    """fit-basis per cluster, then merge-basis: the SVD of every training material stacked."""
    from cgstore.btfstore.sparse.linear_models import read_model
    from cgstore.formats.color_models import get_color_model

    db = tiny_db.entries[0].path
    for cls in ("leather", "wood"):
        r = cli("fit-basis", db, "--cluster", cls, "--rank", 100, "--material-ranks", 64,
                "-o", tmp_path / f"{cls}.h5")  # fmt: skip
        assert r.exit_code == 0, r.output
    r = cli("merge-basis", tmp_path / "leather.h5", tmp_path / "wood.h5", "-o",
            tmp_path / "g.h5", "--rank", 30, "--json")  # fmt: skip
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["clusters"] == ["leather", "wood"] and info["ranks"] == [30, 30, 30]
    assert len(info["training_materials"]) == 6
    glob = read_model(tmp_path / "g.h5", "btf_basis/global")
    yuv = get_color_model("yuv_log")
    for c in range(3):
        cols = []
        for e in tiny_db.entries:
            ds = store.open_dataset(*e.ref)
            coded = yuv.encode(ds.reflectance.values.astype(np.float64), axis=2)[:, :, c]
            ds.close()
            cols.append(coded.reshape(100, -1))
        s = np.linalg.svd(np.hstack(cols), compute_uv=False)
        # material ranks 64 = all texels, cluster ranks 100 = all rows: the merges lose nothing
        np.testing.assert_allclose(glob.bases[c].S, s[:30], rtol=2e-5)
    r = cli("merge-basis", db, "-o", tmp_path / "x.h5")
    assert isinstance(r.exception, ParameterError) and "fit a basis with" in str(r.exception)


def test_plan_units_and_conditioning_on_the_command_line(cli, tiny_db, tmp_path):
    from cgstore.formats.errors import CgstoreError

    db = tiny_db.entries[0].path
    basis = tmp_path / "b.h5"
    r = cli("fit-basis", db, "--cluster", "wood", "--rank", 12, "--material-ranks", 8, "-o", basis)
    assert r.exit_code == 0, r.output
    r = cli("plan", basis, "--device", "dome", "--samples", 15, "--steps", 50, "--json")
    assert r.exit_code == 0, r.output
    by_light = json.loads(r.output)
    assert (by_light["unit"], by_light["condition"], by_light["shots"]) == ("light", "logY", 2)
    assert by_light["samples"] == 20 and set(by_light["kappa"]) == {"logY", "U/Y", "V/Y"}
    # every channel's kappa is stored with its basis group
    for name, group in (("logY", "logY"), ("U/Y", "U_Y"), ("V/Y", "V_Y")):
        ds = store.open_dataset(basis, f"btf_basis/wood/{group}")
        assert float(ds.attrs["condition_number"]) == pytest.approx(by_light["kappa"][name])
        assert ds.attrs["plan_unit"] == "light" and ds.attrs["plan_condition"] == "logY"
        ds.close()
    r = cli("plan", basis, "--device", "dome", "--unit", "view", "--condition", "max",
            "--samples", 15, "--steps", 50, "--json")  # fmt: skip
    assert r.exit_code == 0, r.output
    by_view = json.loads(r.output)
    assert (by_view["unit"], by_view["condition"], by_view["shots"]) == ("view", "max", 2)
    assert by_view["kappa_max"] == max(by_view["kappa"].values())
    r = cli("plan", basis, "--samples", 15, "--steps", 10)
    assert r.exit_code == 0 and "kappa(M U) logY" in r.output and "(minimised)" in r.output
    r = cli("plan", basis, "--unit", "view", "--samples", 15)
    assert isinstance(r.exception, CgstoreError) and "applies to --device dome" in str(r.exception)
    r = cli("plan", basis, "--condition", "Q", "--samples", 15)
    assert isinstance(r.exception, ParameterError) and "use one of logY, U/Y, V/Y or max" in str(
        r.exception
    )

"""The CLI in-process (argument lists) and one real subprocess run of `cgstore demo`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cgstore.tools.cli import main


def test_help_lists_the_commands(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in ("convert", "inspect", "validate", "demo"):
        assert name in out


@pytest.mark.parametrize("command", ["convert", "inspect", "validate", "demo"])
def test_every_command_has_help(capsys, command):
    assert main([command, "--help"]) == 0
    assert "Usage: cgstore " + command in capsys.readouterr().out


def test_usage_error_exits_2(capsys):
    assert main(["inspect"]) == 2
    assert "Missing argument" in capsys.readouterr().err
    assert main(["no-such-command"]) == 2


def test_inspect_text_and_json(sample_store, capsys):
    assert main(["inspect", str(sample_store)]) == 0
    text = capsys.readouterr().out
    assert "/btf/sample  [btf v1, ok]" in text
    assert "reflectance(light, view, channel, y, x) float32" in text
    assert main(["inspect", str(sample_store), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["valid"] is True
    assert {g["kind"] for g in report["groups"]} == {
        "btf",
        "btf_factors",
        "btf_basis",
        "particles",
        "gaze",
        "descriptors",
    }


def test_inspect_stats_match_numpy(sample_store, sample_datasets, capsys):
    assert main(["inspect", str(sample_store), "gaze/synthetic_walk", "--json", "--stats"]) == 0
    report = json.loads(capsys.readouterr().out)
    (group,) = report["groups"]
    stats = {v["name"]: v["stats"] for v in group["variables"]}
    eye = sample_datasets["gaze/synthetic_walk"].eye_pitch.values.astype(np.float64)
    assert stats["eye_pitch"]["nan_count"] == int(np.isnan(eye).sum()) > 0
    assert stats["eye_pitch"]["mean"] == pytest.approx(np.nanmean(eye), rel=1e-12)
    assert stats["eye_pitch"]["min"] == pytest.approx(np.nanmin(eye))
    assert stats["eye_pitch"]["max"] == pytest.approx(np.nanmax(eye))


def test_validate_ok(sample_store, capsys):
    assert main(["validate", str(sample_store)]) == 0
    assert "/particles/falling_cube: particles v1 ok" in capsys.readouterr().out


def test_convert_then_inspect(sample_store, tmp_path, capsys):
    out = tmp_path / "out.h5"
    assert (
        main(
            [
                "convert",
                str(sample_store),
                str(out),
                "--group",
                "particles",
                "--chunks",
                "frame=2,particle=64",
                "--compression",
                "gzip:6",
            ]
        )
        == 0
    )
    assert "wrote" in capsys.readouterr().out
    assert main(["inspect", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    pos = next(v for v in report["groups"][0]["variables"] if v["name"] == "position")
    assert pos["chunks"] == [2, 64, 3]
    assert pos["compression"] == "gzip:6+shuffle"


def test_bad_option_values_exit_1(sample_store, tmp_path, capsys):
    assert main(["convert", str(sample_store), str(tmp_path / "o.h5"), "--chunks", "y=0"]) == 1
    assert "bad chunk setting 'y=0'" in capsys.readouterr().err
    assert main(["convert", str(sample_store), str(tmp_path / "o.h5"), "--compression", "zip"]) == 1
    assert "unknown compression 'zip'" in capsys.readouterr().err


def test_debug_shows_the_traceback(tmp_path):
    from cgstore.formats.errors import StoreError

    with pytest.raises(StoreError):
        main(["--debug", "inspect", str(tmp_path / "missing.h5")])


def test_demo_subprocess(tmp_path):
    env = dict(os.environ)
    exe = Path(sys.executable).with_name("cgstore")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "cgstore.tools.cli"]
    out = subprocess.run(
        cmd + ["demo"], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
    )
    assert out.returncode == 0, out.stderr
    demo = tmp_path / "cgstore-demo" / "demo.h5"
    assert demo.exists()
    assert "/btf/sample  [btf v1, ok]" in out.stdout
    assert "engine='cgstore'" in out.stdout
    import xarray as xr

    tree = xr.open_datatree(demo, engine="h5netcdf")
    assert tree["particles/falling_cube"].attrs["cgstore_kind"] == "particles"
    tree.close()


def test_import_and_help_stay_light():
    code = (
        "import sys, formats, formats.schemas, formats.registry, tools.cli\n"
        "heavy = [m for m in ('xarray', 'h5py', 'dask', 'numba', 'vtk', 'cv2', 'scipy')"
        " if m in sys.modules]\n"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


def test_schemas_docs_come_from_the_declarations(capsys):
    from cgstore.formats.schemas import SCHEMAS

    assert main(["schemas"]) == 0
    out = capsys.readouterr().out
    for schema in SCHEMAS.values():
        assert f"## `{schema.kind}` (version {schema.version})" in out
        for var in schema.variables:
            assert f"| `{var.name}`" in out
    assert main(["schemas", "teapot"]) == 1
    assert "unknown cgstore_kind 'teapot'" in capsys.readouterr().err

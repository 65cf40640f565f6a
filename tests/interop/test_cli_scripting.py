"""Commands that script and explain themselves: refusals that name the CLI option."""

from __future__ import annotations

import json

from cgstore.tools.cli import main


def test_chunks_for_a_missing_dimension_is_refused(sample_store, tmp_path, capsys):
    code = main(["convert", str(sample_store), str(tmp_path / "o.h5"), "--chunks", "foo=3"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and not (tmp_path / "o.h5").exists()
    assert err.startswith("cgstore: error: --chunks foo=3: no dimension 'foo' in the datasets")
    assert "light" in err and len(err.splitlines()) == 1


def test_misspelt_reader_option_is_refused_with_a_suggestion(tmp_path, capsys):
    from btf_bonn_fixtures import factors_dataset
    from cgstore.formats import registry

    src = tmp_path / "m.btf"
    registry.write(src, {"btf/m": factors_dataset()})
    argv = ["convert", str(src), str(tmp_path / "o.h5"), "--option", "imag_origin=bottom-left"]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err == (
        f"cgstore: error: {src}: --option imag_origin: format 'ubo2014' has no such option "
        "(it takes: image_origin, group, fill, layout, scalar_size); did you mean image_origin?"
    )
    argv[-1] = "image_origin=bottom-left"
    assert main(argv) == 0


def test_errors_name_cli_options(sample_store, tmp_path, capsys):
    assert main(["export", "paraview", str(sample_store), str(tmp_path / "x.pvd")]) == 1
    err = capsys.readouterr().err
    assert "choose one with --group" in err and "group=..." not in err
    target = tmp_path / "o.h5"
    target.write_bytes(b"")
    assert main(["convert", str(sample_store), str(target)]) == 1
    err = capsys.readouterr().err
    assert "pass --force to replace it" in err and "overwrite=True" not in err


def test_export_json_lists_files_frames_and_times(sample_store, tmp_path, capsys):
    out = tmp_path / "p.vtkhdf"
    argv = ["export", "paraview", str(sample_store), str(out), "--format", "vtkhdf"]
    assert main([*argv, "--group", "particles/falling_cube", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["files"] == [str(out)] and report["frames"] == list(range(6))
    assert len(report["times"]) == 6 and report["format"] == "vtkhdf"


def _water_run(tmp_path):
    from cgstore.formats import store
    from cgstore.formats.samples import sample_particles

    ds = sample_particles(n_frames=3)
    ds["phase"] = ds["phase"].copy(data=ds["phase"].values * 0 + 1)  # all water, no ice
    path = tmp_path / "water.h5"
    store.write_datasets(path, {"particles/water": ds})
    return path


def test_sim_stats_json_and_csv_agree_and_the_plot_has_no_melt_panel(tmp_path, capsys):
    from cgstore.sims.sph.analytics import run_stats, stats_panels

    path = _water_run(tmp_path)
    assert main(["sim", "stats", str(path), "--json", "--plot", str(tmp_path / "s.png")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["frames"]) == 3 and report["plot"] == str(tmp_path / "s.png")
    assert all(f["melt_fraction"] is None for f in report["frames"])  # NaN -> null, no ice
    assert main(["sim", "stats", str(path), "--csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (
        "frame,time_s,melt_fraction_1,ice_mass_kg,front_position_m,kinetic_energy_J"
    )
    first = lines[1].split(",")
    assert float(first[1]) == report["frames"][0]["time"] and first[2] == ""
    assert float(first[5]) == report["frames"][0]["kinetic_energy"]
    labels = [label for label, _ in stats_panels(run_stats(path))]
    assert "melted fraction of ice" not in labels and "kinetic energy (J)" in labels
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sim_stats_plot_of_an_ice_run_keeps_the_melt_panel(sample_store):
    from cgstore.sims.sph.analytics import run_stats, stats_panels

    labels = [label for label, _ in stats_panels(run_stats(sample_store, "particles/falling_cube"))]
    assert labels[0] == "melted fraction of ice"


def test_validate_and_convert_json(sample_store, tmp_path, capsys):
    assert main(["validate", str(sample_store), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert sorted(g["kind"] for g in report["groups"]) == sorted(
        ["btf", "btf_factors", "btf_basis", "particles", "gaze", "descriptors"]
    )
    out = tmp_path / "o.h5"
    assert main(["convert", str(sample_store), str(out), "--group", "btf", "--json"]) == 0
    written = json.loads(capsys.readouterr().out)
    assert written == {"target": str(out), "format": "cgstore", "groups": ["/btf/sample"]}


def test_dask_runner_sends_absolute_store_paths(tmp_path, monkeypatch):
    """Workers open the store themselves, in their own working directory."""
    from dataclasses import dataclass
    from pathlib import Path

    from cgstore.btfstore.factorize.distributed import DaskRunner

    @dataclass(frozen=True)
    class Matrix:
        path: Path
        group: str

    class Client:  # records what would travel to the workers
        def __init__(self):
            self.sent = []

        def submit(self, fn, matrix, *args, pure=False):
            self.sent.append(matrix)
            return matrix

        def gather(self, futures):
            return futures

    monkeypatch.chdir(tmp_path)
    client = Client()
    DaskRunner(client).map(len, Matrix(Path("btf.h5"), "/btf/a"), [(0, 1), (1, 2)])
    assert [m.path for m in client.sent] == [tmp_path / "btf.h5"] * 2
    assert client.sent[0].group == "/btf/a"

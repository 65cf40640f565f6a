"""Streaming runs into the store: resume, kills, concurrent readers, analytics, CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from _sph_scenes import box
from cgstore.formats import store
from cgstore.formats.schemas.particles import PHASES
from cgstore.sims.sph.analytics import plot_stats, run_stats, stats_many
from cgstore.sims.sph.run import load_checkpoint, open_when_free, resume_run, run_scene
from cgstore.sims.sph.scenes import dam_break
from cgstore.tools.cli import main

REPO = Path(__file__).resolve().parents[3]
FRAME_VARS = ("time", "position", "velocity", "temperature", "density", "phase", "melt_fraction")


def _small_dam(steps=60, every=10):
    sc = dam_break(resolution=6)
    sc["output"] = {"steps": steps, "frame_every": every, "t_end": None}
    return sc


def _melting(steps=60, every=10):
    """2-D ice block in warm water with conductivities x 1e5, so it melts in a few steps."""
    return {
        "name": "melt",
        "dim": 2,
        "spacing": 0.01,
        "domain": {"lo": [0, 0, 0], "hi": [0.12, 0, 0.1]},
        "materials": {
            "sound_speed": 10.0,
            "ice": {"conductivity": 2.22e5},
            "water": {"conductivity": 0.6e5},
        },
        "bodies": [
            box("ice", "ice", [0.04, 0, 0.0], [0.08, 0, 0.04], -1.0),
            box("w1", "water", [0.0, 0, 0.0], [0.035, 0, 0.06], 60.0),
            box("w2", "water", [0.085, 0, 0.0], [0.12, 0, 0.06], 60.0),
        ],
        "solver": {"artificial_viscosity": 0.05, "pressure_clamp": "all"},
        "output": {"steps": steps, "frame_every": every},
    }


def _frames(path):
    with store.open_dataset(path) as ds:
        return {v: ds[v].values.copy() for v in FRAME_VARS}


def _assert_same_run(a, b):
    for v in FRAME_VARS:
        assert a[v].shape == b[v].shape, v
        assert np.array_equal(a[v], b[v], equal_nan=True), v


def test_resumed_run_equals_the_uninterrupted_one(tmp_path):
    sc = _melting()
    ref = run_scene(sc, tmp_path / "ref.h5")
    part = run_scene(sc, tmp_path / "part.h5", max_frames=3)
    assert part.frames == 3 and part.steps == 20
    done = resume_run(tmp_path / "part.h5")
    assert (done.frames, done.steps) == (ref.frames, ref.steps) == (7, 60)
    _assert_same_run(_frames(tmp_path / "ref.h5"), _frames(tmp_path / "part.h5"))
    melt = _frames(tmp_path / "ref.h5")["melt_fraction"]
    assert melt[-1].max() > 0.5  # the scene really melts (so phase change is covered)


def test_frame_appended_after_the_last_checkpoint_is_dropped_on_resume(tmp_path):
    sc = _small_dam()
    run_scene(sc, tmp_path / "ref.h5")
    p = tmp_path / "p.h5"
    run_scene(sc, p, max_frames=2)
    # a kill between "append frame" and "write checkpoint" leaves one extra frame
    last = _frames(p)
    with store.append(p) as st:
        st.append("particles/dam_break", "frame", {v: last[v][-1:] + 0 for v in FRAME_VARS})
    assert store.open_dataset(p).sizes["frame"] == 3
    _, _, frames = load_checkpoint(p)
    assert frames == 2
    resume_run(p)
    _assert_same_run(_frames(tmp_path / "ref.h5"), _frames(p))


def test_killed_run_leaves_a_readable_store_that_resumes_exactly(tmp_path):
    sc = _small_dam(steps=3000, every=10)
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps(sc))
    out = tmp_path / "killed.h5"
    code = (
        "import json, sys; from sims.sph.run import run_scene; "
        f"run_scene(json.load(open({str(scene_file)!r})), {str(out)!r})"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO)
    seen = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if out.exists():
                try:
                    ds = open_when_free(out, timeout_s=5)
                except Exception:  # the file is being created (temp + rename)
                    ds = None
                if ds is not None:
                    # a concurrent reader always sees complete, ordered frames
                    t = ds["time"].values
                    assert np.all(np.diff(t) > 0)
                    assert np.isfinite(ds["position"].values).all()
                    seen.append(ds.sizes["frame"])
                    if seen[-1] >= 5:
                        break
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    assert seen == sorted(seen) and seen[-1] >= 5
    with store.open_dataset(out) as ds:  # still a valid store after SIGKILL
        n_killed = ds.sizes["frame"]
        assert n_killed >= 5
    resume_run(out, max_frames=n_killed + 3)
    ref = tmp_path / "ref.h5"
    run_scene(sc, ref, max_frames=n_killed + 3)
    _assert_same_run(_frames(ref), _frames(out))


def test_analytics_over_frame_blocks_match_direct_computation(tmp_path):
    p = tmp_path / "m.h5"
    run_scene(_melting(), p)
    st = run_stats(p)
    small = run_stats(p, max_bytes=1)  # one frame per block: out-of-core == in memory
    for v in ("melt_fraction", "ice_mass", "kinetic_energy", "front_position"):
        np.testing.assert_array_equal(st[v].values, small[v].values)
    with store.open_dataset(p) as ds:
        ds = ds.load()
    m = ds["mass"].values.astype(float)
    v = ds["velocity"].values.astype(float)
    np.testing.assert_allclose(
        st["kinetic_energy"].values, 0.5 * (m * (v**2).sum(-1)).sum(-1), rtol=1e-10
    )
    water = ds["phase"].values == PHASES["water"]
    x = np.where(water, ds["position"].values[..., 0], -np.inf).max(-1)
    np.testing.assert_allclose(st["front_position"].values, x, rtol=1e-12)
    melt = st["melt_fraction"].values
    assert melt[0] == 0 and melt[-1] > 0.3
    assert np.all(np.diff(melt) >= -1e-6)
    ice0 = ds["phase"].values[0] == PHASES["ice"]
    np.testing.assert_allclose(
        st["ice_mass"].values[-1] + melt[-1] * m[ice0].sum(), m[ice0].sum(), rtol=1e-6
    )
    assert plot_stats(st, tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_stats_of_many_stores_on_a_local_dask_cluster(tmp_path):
    from distributed import Client, LocalCluster

    paths = []
    for i, steps in enumerate((20, 30)):
        paths.append(tmp_path / f"r{i}.h5")
        run_scene(_small_dam(steps=steps), paths[-1])
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False) as cluster:
        with Client(cluster) as client:
            out = stats_many(paths, scheduler=client)
    for p, st in zip(paths, out, strict=True):
        np.testing.assert_array_equal(
            st["kinetic_energy"].values, run_stats(p)["kinetic_energy"].values
        )
    assert [s.sizes["frame"] for s in out] == [3, 4]


def test_store_layout_follows_the_particles_schema(tmp_path):
    p = tmp_path / "d.h5"
    run_scene(_small_dam(steps=20), p)
    with store.open_dataset(p) as ds:
        assert ds.attrs["cgstore_kind"] == "particles"
        assert json.loads(ds.attrs["scene"])["name"] == "dam_break"
        assert ds["position"].dtype == np.float32 and ds["phase"].dtype == np.int8
    with h5py.File(p, "r") as f:
        g = f["particles/dam_break"]
        assert g["position"].maxshape[0] is None  # frame is unlimited
        assert g["checkpoint_a_position"].dtype == np.float64


def test_cli_runs_resumes_summarises_and_exports(tmp_path, capsys):
    assert main(["sim", "scenes"]) == 0
    listed = capsys.readouterr().out
    for name in ("ice_cube_warm_air", "ice_partially_submerged", "hair_dryer_icicles", "dam_break"):
        assert name in listed
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps(_small_dam()))
    out = tmp_path / "o.h5"
    assert main(["sim", "run", str(scene), str(out), "--steps", "20", "--no-progress"]) == 0
    assert "3 frames, 20 steps" in capsys.readouterr().out
    assert main(["sim", "resume", str(out), "--steps", "40", "--no-progress"]) == 0
    assert "5 frames, 40 steps" in capsys.readouterr().out
    png = tmp_path / "s.png"
    assert main(["sim", "stats", str(out), "--plot", str(png)]) == 0
    assert png.exists() and "kinetic_J" in capsys.readouterr().out
    assert (
        main(
            [
                "export",
                "paraview",
                str(out),
                str(tmp_path / "o.vtkhdf"),
                "--format",
                "vtkhdf",
                "--frames",
                "0:5:2",
            ]
        )
        == 0
    )
    assert "3 frames" in capsys.readouterr().out
    fixed = tmp_path / "fixed.h5"
    args = ["sim", "run", str(scene), str(fixed), "--steps", "4", "--no-progress"]
    assert main([*args, "--dt", "2e-4"]) == 0
    with store.open_dataset(fixed) as ds:  # the stored scene records the step chosen
        assert json.loads(ds.attrs["scene"])["solver"]["dt"] == 2e-4
        assert ds["time"].values[-1] == pytest.approx(8e-4)
    assert main([*args, "--dt", "adaptive", "--force"]) == 0
    with store.open_dataset(fixed) as ds:
        assert json.loads(ds.attrs["scene"])["solver"]["dt"] is None
    assert main([*args, "--dt", "-1", "--force"]) != 0
    assert main(["sim", "run", "no_such_scene", str(tmp_path / "x.h5")]) == 1
    assert "not a built-in scene" in capsys.readouterr().err
    assert main(["sim", "run", str(scene), str(out), "--steps", "5"]) == 1
    assert "already exists" in capsys.readouterr().err


@pytest.mark.parametrize(
    "name", ["ice_cube_warm_air", "ice_partially_submerged", "hair_dryer_icicles", "dam_break"]
)
def test_every_builtin_scene_runs_a_few_steps(tmp_path, name):
    from cgstore.sims.sph.scenes import BUILTIN, validate_scene

    sc = validate_scene(BUILTIN[name]())
    sc["spacing"] = sc["spacing"] * (3.0 if sc["dim"] == 3 else 1.0)
    sc["output"] = {"steps": 4, "frame_every": 2, "t_end": None}
    r = run_scene(sc, tmp_path / f"{name}.h5")
    assert r.frames == 3
    with store.open_dataset(tmp_path / f"{name}.h5") as ds:
        assert np.isfinite(ds["position"].values).all()

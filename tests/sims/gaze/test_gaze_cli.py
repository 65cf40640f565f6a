"""The `cgstore gaze` commands and `cgstore convert --eye`, in-process, on the real files."""

from __future__ import annotations

import json
import math

import numpy as np
import xarray as xr
from cgstore.formats.readers.bvh import read_bvh_trial
from cgstore.sims.gaze import model
from cgstore.sims.gaze.model import Character, Obstacle
from cgstore.tools.cli import main
from gaze_sim_helpers import PIG, PUPIL_GAZE

GROUP = "/gaze/PiG_Motion-FlatFoot-Full"


def test_convert_with_eye_then_fit_then_plot(tmp_path, capsys):
    store = tmp_path / "trial.h5"
    assert main(["convert", str(PIG), str(store), "--eye", str(PUPIL_GAZE)]) == 0
    capsys.readouterr()
    ds = xr.open_dataset(store, group=GROUP, engine="h5netcdf")
    for dim, rate in (("time_mocap", 100.0), ("time_analog", 1000.0)):
        assert ds[dim].attrs["rate_hz"] == rate
    assert {"time_eye", "time_imu"} <= set(ds.dims)
    assert ds.sizes["time_eye"] == 8567 and ds.sizes["time_mocap"] == 315
    ds.close()

    assert main(["gaze", "fit", str(store), "PiG_Motion-FlatFoot-Full", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["group"] == GROUP and len(report["cycles"]) == 6
    assert all(c["rmse_head_deg"] < 1.0 for c in report["cycles"])
    fitted = xr.open_dataset(store, group=GROUP, engine="cgstore")
    assert fitted.fit_parameter.dims == ("cycle", "parameter")
    np.testing.assert_allclose(
        fitted.fit_rmse_head.values, [c["rmse_head_deg"] for c in report["cycles"]]
    )
    assert "model_head_pitch" in fitted and "model_eye_pitch" in fitted
    assert fitted.sizes["time_eye"] == 8567  # the eye stream kept its own clock
    fitted.close()

    assert main(["gaze", "fit", str(store), GROUP, "--cycles", "stride"]) == 0
    out = capsys.readouterr().out
    assert "3 stride cycles" in out and "mean RMSE head" in out

    png = tmp_path / "fit.png"
    assert main(["gaze", "plot", str(store), "PiG_Motion-FlatFoot-Full", str(png)]) == 0
    import matplotlib.image as mpimg

    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 300


def test_generate_bvh_reads_back_with_the_intended_rotations(tmp_path, capsys):
    out = tmp_path / "walk.bvh"
    args = ["gaze", "generate", "--scene", "walking", "--obstacle", "5", "--obstacle", "8,0.5,0,3"]
    args += ["--fps", "50", "--alpha", "2", "--theta-b", "4", "--choice", "saliency", str(out)]
    assert main(args) == 0
    assert "walking" in capsys.readouterr().out
    back = read_bvh_trial(out)
    expected = model.generate_scene(
        "walking",
        [Obstacle((5.0, 0.0, 0.0)), Obstacle((8.0, 0.5, 0.0), saliency=3.0)],
        Character(alpha=2.0, theta_b_rad=math.radians(4)),
        fps=50.0,
        attention=model.Attention("saliency"),
    )
    names = list(back.joint.values)
    x = list(back.joint_rotation_order.values[names.index("Head")]).index("X")
    np.testing.assert_allclose(
        back.joint_rotation.values[:, names.index("Head"), x], expected.head_pitch, atol=1e-6
    )
    np.testing.assert_allclose(
        back.joint_rotation.values[:, names.index("LeftEye"), x], expected.eye_pitch, atol=1e-6
    )
    np.testing.assert_allclose(back.time_bvh.attrs["rate_hz"], 50.0)
    # the root walks along +Z (BVH forward) at the scene's speed
    z = back.joint_position.values[:, names.index("Hips"), 2]
    np.testing.assert_allclose(np.diff(z), model.SCENES["walking"].speed_m_s / 50.0, atol=1e-6)


def test_generate_stairs_store(tmp_path, capsys):
    out = tmp_path / "stairs.h5"
    assert main(["gaze", "generate", "--scene", "stairs", "--fps", "30", str(out)]) == 0
    capsys.readouterr()
    ds = xr.open_dataset(out, group="/gaze/generated", engine="cgstore")
    assert ds.attrs["scene"] == "stairs" and ds.sizes["obstacle"] == 8
    assert ds.head_pitch.dims == ("time_mocap",) and ds.eye_pitch.dims == ("time_eye",)
    assert float(ds.ground_height.max()) > 1.0


def test_fit_a_generated_trial_on_its_stored_cycles(tmp_path, capsys):
    store = tmp_path / "gen.h5"
    assert main(["gaze", "generate", "--obstacle", "6", "--fps", "100", str(store)]) == 0
    capsys.readouterr()
    assert main(["gaze", "fit", str(store), "generated", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    attended = [c for c in report["cycles"] if c["theta_hmax_deg"] > 2]
    assert len(attended) >= 5
    # noise-free model curves: the model fits itself (up to the neighbours' tails)
    assert all(c["rmse_head_deg"] < 0.05 for c in attended)
    assert all(abs(c["alpha"] - 1.5) < 0.1 for c in attended)


def test_generate_along_a_path(tmp_path, capsys):
    out = tmp_path / "turn.bvh"
    args = ["gaze", "generate", "--obstacle", "4,2,0", "--path", "0,0;3,0;3,6", str(out)]
    assert main(args + ["--fps", "30"]) == 0
    capsys.readouterr()
    back = read_bvh_trial(out)
    assert back.joint_rotation_order.values[0] == "YXZ"
    hips = back.joint_position.values[:, 0]
    np.testing.assert_allclose(hips[0, [0, 2]], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(hips[-1, [0, 2]], [6.0, 3.0], atol=0.05)  # BVH X = y, Z = x
    assert main(["gaze", "generate", "--obstacle", "4", "--path", "0,0", str(out)]) == 1
    assert "bad --path" in capsys.readouterr().err


def test_cli_errors(tmp_path, capsys):
    assert main(["gaze", "generate", "--scene", "walking", str(tmp_path / "x.bvh")]) == 1
    assert "needs at least one --obstacle" in capsys.readouterr().err
    assert main(["gaze", "generate", "--obstacle", "a,b", str(tmp_path / "x.bvh")]) == 1
    assert "bad obstacle 'a,b'" in capsys.readouterr().err
    store = tmp_path / "s.h5"
    assert main(["gaze", "generate", "--obstacle", "4", str(store)]) == 0
    capsys.readouterr()
    assert main(["gaze", "fit", str(store), "nosuchtrial"]) == 1
    assert "no dataset group" in capsys.readouterr().err
    assert main(["gaze", "plot", str(store), "generated", str(tmp_path / "p.png")]) == 1
    assert "run `cgstore gaze fit` first" in capsys.readouterr().err


def test_fit_and_plot_a_bvh_trial_and_a_c3d_with_events(tmp_path, capsys):
    from gaze_sim_helpers import DATA

    store = tmp_path / "walk.h5"
    assert main(["convert", str(DATA / "bvh" / "walk01.bvh"), str(store)]) == 0
    capsys.readouterr()
    assert main(["gaze", "fit", str(store), "walk01"]) == 0
    out = capsys.readouterr().out
    assert "heel strikes: detected, head pitch: bvh" in out
    assert "head: bvh joint (Head), up axis Y" in out
    assert "rmse_eye_deg nan: no eye stream in the trial" in out
    png = tmp_path / "walk.png"
    assert main(["gaze", "plot", str(store), "walk01", str(png)]) == 0
    assert png.stat().st_size > 1000

    pig = tmp_path / "pig.h5"
    assert main(["convert", str(PIG), str(pig)]) == 0
    capsys.readouterr()
    assert main(["gaze", "fit", str(pig), "PiG_Motion-FlatFoot-Full", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["cycle_source"] == "events" and report["head"]["preset"] == "plug-in-gait"
    assert report["strike_check"]["n_recorded"] == 7
    assert report["eye_note"].startswith("no eye stream")
    args = ["gaze", "fit", str(pig), "PiG_Motion-FlatFoot-Full", "--head-markers"]
    assert main([*args, "RFHD/RBHD"]) == 0
    assert "head: pairs (RFHD/RBHD), up axis Z" in capsys.readouterr().out
    assert main([*args, "RFHD,LBHD,RBHD", "--events", "detect"]) == 0
    out = capsys.readouterr().out
    assert "head: rigid body (RFHD,LBHD,RBHD)" in out and "heel strikes: detected" in out
    assert main([*args, "NOPE/RBHD"]) == 1
    assert "no marker 'NOPE'" in capsys.readouterr().err


def test_bvh_head_pitch_matches_the_store_of_the_same_generated_motion(tmp_path, capsys):
    """One motion both ways: `gaze generate` as BVH (skeleton) and as a store (head_pitch)."""
    from cgstore.sims.gaze.pipeline import head_pitch

    common = ["--obstacle", "4", "--fps", "60", "--theta-b", "4"]
    assert main(["gaze", "generate", str(tmp_path / "g.bvh"), *common]) == 0
    assert main(["gaze", "generate", str(tmp_path / "g.h5"), *common]) == 0
    capsys.readouterr()
    bvh = read_bvh_trial(tmp_path / "g.bvh")
    stored = xr.open_dataset(tmp_path / "g.h5", group="/gaze/generated", engine="cgstore")
    clock, from_bvh, used, how = head_pitch(bvh, "bvh")
    assert clock == "time_bvh" and used == "bvh" and how["forward"] == [0.0, 0.0, 1.0]
    # world head pitch = body pitch theta_B + the stored head pitch (BVH text: 6 decimals)
    np.testing.assert_allclose(from_bvh, stored.head_pitch.values + math.radians(4), atol=2e-5)
    stored.close()


def test_fit_on_every_shared_trial_fits_or_says_why_in_one_line(tmp_path, capsys):
    """Every C3D/BVH in ../shared/data: fitted when it holds a head, else one clear line."""
    from gaze_sim_helpers import DATA

    files = sorted((DATA / "mocap").glob("*.c3d")) + sorted((DATA / "bvh").glob("*.bvh"))
    fitted = []
    for path in files:
        store = tmp_path / f"{path.stem}.h5"
        assert main(["convert", str(path), str(store)]) == 0, path
        capsys.readouterr()
        code = main(["gaze", "fit", str(store), path.stem, "--json"])
        out, err = capsys.readouterr()
        if code == 0:
            report = json.loads(out)
            assert all(c["rmse_head_deg"] < 1.0 for c in report["cycles"])
            fitted.append(path.name)
        else:
            assert code == 1 and err.count("\n") == 1 and "Traceback" not in err
            assert "no head pitch" in err
    assert fitted == ["PiG_Motion-FlatFoot-Full.c3d", "walk01.bvh"]

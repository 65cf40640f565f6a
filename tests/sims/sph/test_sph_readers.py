"""Reader processes opening a store while a writer process appends frames (lock retry, SWMR)."""

from __future__ import annotations

import hashlib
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
from cgstore.formats import store
from cgstore.sims.sph import swmr
from cgstore.sims.sph.run import resume_run, run_scene
from cgstore.sims.sph.scenes import dam_break

REPO = Path(__file__).resolve().parents[3]
STEPS, EVERY = 300, 10


def _scene():
    sc = dam_break(resolution=6)
    sc["output"] = {"steps": STEPS, "frame_every": EVERY, "t_end": None}
    return sc


def _digest(time_s, position) -> str:
    return hashlib.sha1(
        np.float64(time_s).tobytes() + np.ascontiguousarray(position).tobytes()
    ).hexdigest()


# The writer and the reader meet through files, never through deadlines: the writer
# starts when the reader is ready and, after each frame, waits until the reader has
# read that frame (``.ack-K``), so every frame count is seen whatever the machine's
# load. The reader keeps reading while the writer writes (reads race the appends),
# and its last read comes after the writer has exited (the ``done`` file).
_WRITER = """
import json, sys, time
from pathlib import Path
from cgstore.sims.sph.run import run_scene
out = sys.argv[2]
lockstep = len(sys.argv) > 4
def wait_for(path):
    while not path.exists():
        time.sleep(0.005)
if lockstep:
    wait_for(Path(out + ".reader-ready"))
def on_frame(k, solver):
    if lockstep:
        wait_for(Path(f"{out}.ack-{k}"))
    else:
        time.sleep(0.05)
run_scene(json.load(open(sys.argv[1])), out, swmr=sys.argv[3] == "1", on_frame=on_frame)
"""

_READER = """
import hashlib, json, sys, time
from pathlib import Path
import numpy as np
from cgstore.sims.sph.run import open_when_free
from cgstore.sims.sph.swmr import open_swmr
import h5netcdf, xarray  # imported before the run starts, so the first read is quick
out, log, use_swmr = Path(sys.argv[1]), open(sys.argv[2], "w"), sys.argv[3] == "1"
Path(str(out) + ".reader-ready").touch()
while True:
    done = Path(sys.argv[4]).exists()
    ds = None
    if out.exists():
        try:
            ds = open_swmr(out, timeout_s=5) if use_swmr else open_when_free(out, timeout_s=5)
        except Exception as exc:  # the file is being created (temp + rename), or locked
            ds = None
    if ds is not None:
        t, x = ds["time"].values, ds["position"].values
        digests = [hashlib.sha1(np.float64(t[k]).tobytes()
                   + np.ascontiguousarray(x[k]).tobytes()).hexdigest() for k in range(len(t))]
        log.write(json.dumps(digests) + "\\n")
        log.flush()
        Path(f"{out}.ack-{len(t)}").touch()
    if done and ds is not None:
        break
    time.sleep(0.005)
"""


def _reference(tmp_path):
    ref = tmp_path / "ref.h5"
    run_scene(_scene(), ref)
    with store.open_dataset(ref) as ds:
        t, x = ds["time"].values, ds["position"].values
    return [_digest(t[k], x[k]) for k in range(len(t))]


@pytest.mark.parametrize("use_swmr", [False, True], ids=["lock-retry", "swmr"])
def test_every_read_during_a_run_is_a_prefix_of_the_run(tmp_path, use_swmr):
    ref = _reference(tmp_path)
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps(_scene()))
    out, log, done = tmp_path / "run.h5", tmp_path / "reads.jsonl", tmp_path / "done"
    flag = "1" if use_swmr else "0"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    reader = subprocess.Popen(
        [sys.executable, "-c", _READER, str(out), str(log), flag, str(done)], cwd=REPO, env=env
    )
    try:
        subprocess.run(
            [sys.executable, "-c", _WRITER, str(scene_file), str(out), flag, "wait"],
            cwd=REPO,
            env=env,
            check=True,
            timeout=300,
        )
    finally:
        done.touch()
        reader.wait(300)
    reads = [json.loads(line) for line in log.read_text().splitlines()]
    counts = [len(r) for r in reads]
    # the writer waited for a read of every frame count: the reader saw the run in progress
    assert set(range(2, len(ref) + 1)) <= set(counts), counts
    assert counts == sorted(counts)  # frames only ever appear
    for r in reads:  # every read: whole frames, exactly the run's first ones
        assert r == ref[: len(r)]
    assert counts[-1] == len(ref)  # the last read (after the writer ended) has them all
    if use_swmr:
        import netCDF4

        # a finished SWMR store is an ordinary netCDF-4 file for current readers
        with netCDF4.Dataset(out) as nc:
            g = nc["particles"]["dam_break"]
            assert g["time"].shape == (len(ref),)
        with store.open_dataset(out) as ds:
            assert _digest(ds["time"].values[-1], ds["position"].values[-1]) == ref[-1]


def test_killed_swmr_run_stays_readable_and_resumes_exactly(tmp_path):
    ref = _reference(tmp_path)
    sc = _scene()
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps(sc))
    out = tmp_path / "killed.h5"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(scene_file), str(out), "1"], cwd=REPO, env=env
    )
    try:
        deadline = time.monotonic() + 120
        n = 0
        while time.monotonic() < deadline and n < 5:
            if out.exists():
                try:
                    n = swmr.open_swmr(out, timeout_s=2).sizes["frame"]
                except Exception:
                    n = 0
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    ds = swmr.open_swmr(out)  # SWMR readers open the killed file at once
    n_killed = ds.sizes["frame"]
    assert n_killed >= 5
    with pytest.raises(OSError):  # plain readers refuse it until the flags are cleared
        h5py.File(out, "r").close()
    resume_run(out)  # clears the flags, continues from the last checkpoint in SWMR mode
    with store.open_dataset(out) as ds:
        t, x = ds["time"].values, ds["position"].values
    assert [_digest(t[k], x[k]) for k in range(len(t))] == ref


def test_lookup3_reproduces_hdf5_superblock_checksums(tmp_path):
    p = tmp_path / "s.h5"
    with h5py.File(p, "w", libver="latest") as f:
        f["x"] = np.arange(3)
    head = p.read_bytes()[:48]
    assert head[8] == 3  # superblock version 3
    assert swmr.lookup3(head[:44]) == int.from_bytes(head[44:48], "little")
    assert not swmr.clear_status_flags(p)  # closed cleanly: nothing to clear


def test_cli_swmr_run_and_resume(tmp_path, capsys):
    from cgstore.tools.cli import main

    scene = tmp_path / "s.json"
    scene.write_text(json.dumps(_scene()))
    out = tmp_path / "o.h5"
    argv = ["sim", "run", str(scene), str(out), "--steps", "20", "--swmr", "--no-progress"]
    assert main(argv) == 0
    assert "3 frames, 20 steps" in capsys.readouterr().out
    with h5py.File(out, "r") as f:
        assert f.id.get_create_plist().get_version()[0] == 3  # superblock 3: SWMR-capable
    assert main(["sim", "resume", str(out), "--steps", "40", "--no-progress"]) == 0
    assert swmr.open_swmr(out).sizes["frame"] == 5

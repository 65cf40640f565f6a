"""SWMR stores keep HDF5 1.10's format: the system's h5dump/ncdump (HDF5 1.10) read them."""

from __future__ import annotations

import h5py
import numpy as np
from cgstore.formats import swmr
from cgstore.formats.schemas import particles
from foreign import netcdf4_walk, run_tool


def _stream(tmp_path, n_frames: int = 3):
    rng = np.random.default_rng(2)
    n = 4

    def frame(t: float) -> dict:
        return {
            "time": np.array([t]),
            "position": rng.normal(size=(1, n, 3)).astype(np.float32),
            "velocity": np.zeros((1, n, 3), np.float32),
            "temperature": np.full((1, n), 270.0, np.float32),
            "density": np.full((1, n), 917.0, np.float32),
            "phase": np.zeros((1, n), np.int8),
        }

    first = frame(0.0)
    ds = particles.from_numpy(
        first["time"],
        first["position"],
        first["velocity"],
        first["temperature"],
        first["density"],
        first["phase"],
        np.ones(n, np.float32),
        np.full(n, 917.0, np.float32),
        np.zeros(n, np.float32),
        np.zeros(n, np.int32),
        smoothing_radius_force_m=0.02,
        smoothing_radius_heat_m=0.02,
        time_step_s=1e-3,
    )
    path = tmp_path / "run.h5"
    with swmr.create(path) as st:
        st.write_dataset("particles/run", ds, chunks={"frame": 1})
    writer = swmr.SwmrAppender(path, "/particles/run")
    try:
        for k in range(1, n_frames):
            writer.append(frame(float(k)))
            seen = swmr.open_prefix(path, "particles/run")  # a SWMR reader, while writing
            assert seen.sizes["frame"] == k + 1
    finally:
        writer.close()
    return path


def test_swmr_store_is_hdf5_1_10_format_and_opens_in_the_system_tools(tmp_path):
    path = _stream(tmp_path)
    with h5py.File(path, "r") as f:
        assert f.id.get_create_plist().get_version()[0] == 3  # superblock 3: SWMR-capable
        assert f["particles/run/position"].shape == (3, 4, 3)
    dump = run_tool("h5dump", "-H", path)
    assert dump.returncode == 0, dump.stderr
    assert 'DATASET "position"' in dump.stdout
    nc = run_tool("ncdump", "-h", path)
    assert nc.returncode == 0, nc.stderr
    assert "frame = UNLIMITED ; // (3 currently)" in nc.stdout
    assert netcdf4_walk(path, "/particles/run/position")["/particles/run"]["position"][1] == [
        3,
        4,
        3,
    ]

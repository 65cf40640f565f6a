"""Gaze trials exported for ParaView, read back with VTK's own readers (pyvista's PVD reader)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cgstore.formats import registry, store
from cgstore.formats.schemas import gaze, validate

PIG = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "mocap"
PIG = PIG / "PiG_Motion-FlatFoot-Full.c3d"


@pytest.fixture(scope="module")
def trial_store(tmp_path_factory) -> tuple[Path, str, object]:
    ((group, ds),) = registry.read(PIG).items()
    # add a synthetic eye stream on its own clock (30 Hz) and an obstacle
    t_eye = np.arange(0.0, float(ds.time_mocap[-1]) + 0.1, 1 / 30)
    pitch = np.deg2rad(10 + 5 * np.sin(t_eye))
    pitch[3:5] = np.nan  # a blink
    ds = ds.assign_coords(time_eye=("time_eye", t_eye, {"units": "s"}))
    ds["eye_pitch"] = ("time_eye", pitch.astype(np.float32), {"units": "rad"})
    ds["obstacle_position"] = (("obstacle", "space"), np.array([[1.0, 2.0, 0.0]]), {"units": "m"})
    validate(ds, gaze.SCHEMA)  # still a valid gaze trial
    path = tmp_path_factory.mktemp("gz") / "trial.h5"
    store.write_datasets(path, {group: ds})
    return path, group, ds


def test_pvd_series_read_back_by_vtk(trial_store, tmp_path):
    import pyvista as pv
    from cgstore.formats.paraview import export_paraview

    path, group, ds = trial_store
    frames = [0, 100, 200]  # LFHD is missing in frame 0 (and the first 30): no head point there
    result = export_paraview(path, tmp_path / "walk.pvd", group=group, frames="0:201:100")
    assert result.frames == frames
    reader = pv.get_reader(str(tmp_path / "walk.pvd"))
    np.testing.assert_allclose(reader.time_values, ds.time_mocap.values[frames])
    labels = [str(m) for m in ds.marker.values]
    head_idx = [labels.index(m) for m in ("LFHD", "RFHD", "LBHD", "RBHD")]
    for k, i in enumerate(frames):
        reader.set_active_time_point(k)
        mesh = reader.read()[0]
        pos = ds.marker_position.values[i]
        seen = np.isfinite(pos).all(axis=1)
        role = np.asarray(mesh.point_data["role"])
        assert (role == 0).sum() == seen.sum()
        has_head = bool(seen[head_idx].all())
        assert (role == 1).sum() == int(has_head) and (role == 2).sum() == 1
        np.testing.assert_allclose(np.asarray(mesh.points)[role == 0], pos[seen], atol=1e-6)
        names = list(mesh.point_data["label"])
        assert names[: seen.sum()] == [lab for lab, s in zip(labels, seen, strict=True) if s]
        assert ("head" in names) == has_head and "obstacle_0" in names
        if has_head:
            head = np.asarray(mesh.point_data["head_direction"])[role == 1][0]
            assert np.linalg.norm(head) == pytest.approx(1.0, abs=1e-6)
            centre = np.asarray(mesh.points)[role == 1][0]
            np.testing.assert_allclose(centre, pos[head_idx].mean(axis=0), atol=1e-6)
        np.testing.assert_allclose(np.asarray(mesh.points)[role == 2][0], [1.0, 2.0, 0.0])


def test_gaze_vector_is_head_axis_turned_by_eye_pitch(trial_store, tmp_path):
    import pyvista as pv
    from cgstore.formats.paraview import export_paraview

    path, group, ds = trial_store
    frames = list(range(0, 120, 4))
    export_paraview(path, tmp_path / "g.pvd", group=group, frames=frames)
    reader = pv.get_reader(str(tmp_path / "g.pvd"))
    t_eye = ds.time_eye.values
    pitch = ds.eye_pitch.values.astype(np.float64)
    checked = 0
    for k, i in enumerate(frames):
        reader.set_active_time_point(k)
        mesh = reader.read()[0]
        role = np.asarray(mesh.point_data["role"])
        if not (role == 1).any():
            continue  # head markers occluded in this frame
        valid = int(np.asarray(mesh.point_data["gaze_valid"])[role == 1][0])
        expected = np.interp(ds.time_mocap.values[i], t_eye, pitch)
        assert valid == int(np.isfinite(expected))
        if not valid:
            continue
        h = np.asarray(mesh.point_data["head_direction"])[role == 1][0]
        g = np.asarray(mesh.point_data["gaze_direction"])[role == 1][0]
        angle = np.arccos(np.clip(np.dot(h, g), -1, 1))
        assert angle == pytest.approx(abs(expected), abs=1e-5)
        checked += 1
    assert checked >= 5


def test_trial_without_markers_is_refused(tmp_path):
    from cgstore.formats.errors import StoreError
    from cgstore.formats.paraview import export_paraview
    from cgstore.formats.samples import sample_gaze

    path = tmp_path / "s.h5"
    store.write_datasets(path, {"gaze/synthetic": sample_gaze()})
    with pytest.raises(StoreError, match=r"needs time_mocap and marker_position"):
        export_paraview(path, tmp_path / "x.pvd")

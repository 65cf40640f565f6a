"""Derived signals: head pitch (markers, BVH, IMU), foot height, gait events, cycles, resampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cgstore.formats.errors import NumericalError, ParameterError, SchemaError
from cgstore.formats.readers.c3d import read_c3d_trial
from cgstore.formats.readers.pupil_labs import read_neon
from cgstore.formats.schemas import gaze
from cgstore.sims.gaze import gait, generate, model, signals
from cgstore.sims.gaze.model import Character, Obstacle
from gaze_sim_helpers import PIG, PUPIL_GAZE


@pytest.fixture(scope="module")
def pig():
    return read_c3d_trial(PIG)


def _markers(positions: dict[str, np.ndarray]) -> object:
    names = list(positions)
    pos = np.stack([positions[n] for n in names], axis=1).astype(np.float32)
    t = np.arange(pos.shape[0]) / 100.0
    return gaze.from_numpy({"mocap": t}, {"marker": names, "marker_position": pos})


def test_head_pitch_from_marker_pairs_closed_form():
    angles = np.radians([0.0, 10.0, -20.0, 35.0])
    r = 0.1
    front = np.stack([r * np.cos(angles), np.zeros(4), 1.6 - r * np.sin(angles)], axis=1)
    back = np.tile([0.0, 0.0, 1.6], (4, 1))
    ds = _markers(
        {
            "LFHD": front + [0, 0.05, 0],
            "LBHD": back + [0, 0.05, 0],
            "RFHD": front - [0, 0.05, 0],
            "RBHD": back - [0, 0.05, 0],
            "LHEE": np.tile([0.0, 0.05, 0.05], (4, 1)),
        }
    )
    np.testing.assert_allclose(signals.head_pitch_from_markers(ds), angles, atol=1e-6)
    # one pair missing in a frame: the other pair alone is used
    pos = ds.marker_position.values.copy()
    pos[2, 0] = np.nan
    ds2 = ds.copy(data={**{k: v.values for k, v in ds.data_vars.items()}, "marker_position": pos})
    np.testing.assert_allclose(signals.head_pitch_from_markers(ds2), angles, atol=1e-6)


def test_head_pitch_on_the_real_trial(pig):
    assert signals.vertical_axis(pig) == 2  # Vicon: Z up
    h = signals.head_pitch_from_markers(pig)
    # LFHD is missing in 30 frames; the right pair carries those frames
    assert np.isfinite(h).all()
    deg = np.degrees(h)
    # Plug-in Gait front head markers sit higher than the back ones: about -12 deg upright,
    # with a few degrees of oscillation while walking
    assert -16 < deg.min() < deg.max() < -7
    with pytest.raises(SchemaError, match="no complete head-marker pair"):
        signals.head_pitch_from_markers(pig, [("NOPE", "LBHD")])


def test_foot_height_and_heel_strikes(pig):
    fh = signals.foot_height(pig)
    assert set(fh) == {"LHEE", "RHEE", "LTOE", "RTOE"}
    for v in fh.values():
        assert abs(np.nanpercentile(v, 2)) < 1e-9 and np.nanmax(v) < 0.35
    detected = gait.detect_heel_strikes(pig)
    recorded = gait.strikes_from_events(pig)
    assert len(recorded["left"]) == 3 and len(recorded["right"]) == 4
    matched = 0
    for foot in ("left", "right"):
        for t in detected[foot]:
            gap = np.min(np.abs(recorded[foot] - t))
            assert gap < 0.08  # Zeni's heel-ahead-of-pelvis maximum is a few frames early
            matched += 1
    assert matched >= 5


def test_step_and_stride_cycles(pig):
    steps, src = gait.trial_cycles(pig, kind="step")
    assert src == "events" and steps.n_peaks == 1 and steps.start.size == 6
    assert np.all(steps.end > steps.start)
    assert steps.foot[:2] == ["right", "left"]
    strides, _ = gait.trial_cycles(pig, kind="stride", foot="right")
    assert strides.n_peaks == 2 and strides.start.size == 3
    np.testing.assert_allclose(strides.start, [0.06, 1.07, 2.10], atol=1e-6)
    detected, src = gait.trial_cycles(pig, kind="step", source="detect")
    assert src == "detected" and detected.start.size >= 3
    with pytest.raises(ParameterError, match="expected step or stride"):
        gait.trial_cycles(pig, kind="hop")


def test_head_pitch_from_bvh_head_joint():
    ch = Character(theta_b_rad=math.radians(5))
    gen = model.generate_scene("walking", [Obstacle((4.0, 0.0, 0.0))], ch, fps=60, duration_s=3)
    ds = generate.to_dataset(gen)
    world = signals.head_pitch_from_bvh(ds)
    np.testing.assert_allclose(world, gen.head_pitch + math.radians(5), atol=1e-9)


def test_head_pitch_from_imu_sign():
    ds = read_neon(PUPIL_GAZE)
    h = signals.head_pitch_from_imu(ds)
    np.testing.assert_allclose(h, -ds.imu_pitch.values)
    assert h.shape == (ds.sizes["time_imu"],)


def test_resample_only_when_asked_with_method():
    t_from = np.arange(0, 1.0001, 1 / 60)
    v = np.sin(2 * np.pi * t_from)
    t_to = np.arange(0, 1.0001, 1 / 120)
    out, attrs = signals.resample(v, t_from, t_to, method="linear")
    assert attrs["resample_method"] == "linear"
    np.testing.assert_allclose(attrs["resampled_from_rate_hz"], 60.0)
    np.testing.assert_allclose(out[::2], v, atol=1e-12)
    np.testing.assert_allclose(out[1::2], (v[:-1] + v[1:]) / 2, atol=1e-12)
    near, attrs = signals.resample(v, t_from, t_to[:5] + 0.001, method="nearest")
    np.testing.assert_allclose(near, v[[0, 1, 1, 2, 2]])
    v2 = v.copy()
    v2[10:40] = np.nan
    gapped, _ = signals.resample(v2, t_from, t_to, max_gap_s=0.1)
    assert np.isnan(gapped[25:75]).all() and np.isfinite(gapped[:18]).all()
    with pytest.raises(NumericalError, match="expected linear or nearest"):
        signals.resample(v, t_from, t_to, method="cubic")


def test_fit_stores_foot_heights(pig):
    from cgstore.sims.gaze.pipeline import fit_dataset

    fitted, _ = fit_dataset(pig)
    for side in ("left", "right"):
        h = fitted[f"foot_height_{side}"]
        assert h.dims == ("time_mocap",) and h.attrs["units"] == "m"
        assert -0.01 < float(h.min()) < 0.02 and 0.05 < float(h.max()) < 0.35


def test_resample_onto_stores_the_method_and_keeps_the_original():
    from cgstore.sims.gaze.pipeline import resample_onto

    ds = read_neon(PUPIL_GAZE)
    out = resample_onto(ds, "eye_pitch", "time_imu", method="nearest")
    new = out.eye_pitch_on_imu
    assert new.dims == ("time_imu",) and new.attrs["resample_method"] == "nearest"
    assert new.attrs["resampled_from"] == "time_eye"
    assert out.sizes["time_eye"] == ds.sizes["time_eye"]  # the recording is untouched
    t_eye, t_imu = ds.time_eye.values, ds.time_imu.values
    k = 1000
    nearest = np.argmin(np.abs(t_eye - t_imu[k]))
    assert float(new.values[k]) == pytest.approx(float(ds.eye_pitch.values[nearest]))
    with pytest.raises(ParameterError, match="trial has no clock 'time_mocap'"):
        resample_onto(ds, "eye_pitch", "time_mocap")


def test_head_pitch_from_bvh_on_a_turning_path():
    ch = Character(theta_b_rad=math.radians(6))
    path = [(0.0, 0.0), (3.0, 0.0), (3.0, -5.0)]
    gen = model.generate_scene("walking", [Obstacle((3.0, -3.0, 0.0))], ch, fps=50, path=path)
    ds = generate.to_dataset(gen)
    # yaw does not leak into the pitch: head world pitch is theta_B + theta_H on every leg
    np.testing.assert_allclose(
        signals.head_pitch_from_bvh(ds), gen.head_pitch + math.radians(6), atol=1e-9
    )
    from cgstore.sims.gaze.skeleton import forward_kinematics

    pos, _ = forward_kinematics(ds)
    hips = pos[:, list(ds.joint.values).index("Hips")]
    # BVH Z = model x, BVH X = model y
    np.testing.assert_allclose(hips[:, 2], gen.xy_m[:, 0], atol=1e-9)
    np.testing.assert_allclose(hips[:, 0], gen.xy_m[:, 1], atol=1e-9)

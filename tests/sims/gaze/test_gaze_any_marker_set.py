"""Head pitch and heel strikes for any marker set, subject prefixes and BVH trials.

Synthetic walkers have closed-form head pitch and heel-strike times; the
Kabsch fit is checked against scipy's independent ``Rotation.align_vectors``
on the real Vicon file's tracked box.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cgstore.formats.errors import ParameterError, SchemaError
from cgstore.formats.readers.bvh import read_bvh_trial
from cgstore.formats.readers.c3d import read_c3d_trial
from cgstore.formats.schemas import gaze
from cgstore.sims.gaze import bodypoints, gait, headpose
from cgstore.sims.gaze.pipeline import fit_dataset
from gaze_sim_helpers import DATA, PIG
from scipy.spatial.transform import Rotation

RATE = 100.0
STEP_HZ = 1.0  # one stride per second: heel of each foot leads once per second


def walker(names: dict[str, str], *, prefix: str = "", extra: dict | None = None, seconds=4.0):
    """A walker along +X (Z up) whose head pitches by 0.1 sin(2 pi t) rad (positive down).

    ``names`` maps roles (lfh, rfh, lbh, rbh, top, lheel, rheel, ltoe, rtoe, lasi,
    rasi, sacr) to labels. Heel of the right foot leads the pelvis most at
    t = 0.25 + k, the left at t = 0.75 + k (the heel strikes).
    """
    t = np.arange(int(seconds * RATE)) / RATE
    pitch = 0.1 * np.sin(2 * np.pi * t)
    pelvis = np.stack([1.2 * t, np.zeros_like(t), np.full_like(t, 1.0)], axis=1)
    head_c = pelvis + [0.0, 0.0, 0.6]
    local = {
        "lfh": (0.08, 0.07, 0.0),
        "rfh": (0.08, -0.07, 0.0),
        "lbh": (-0.1, 0.07, 0.0),
        "rbh": (-0.1, -0.07, 0.0),
        "top": (0.0, 0.0, 0.12),
    }
    rot = Rotation.from_euler("y", pitch[:, None])  # +pitch about +Y turns +X down
    tracks = {r: head_c + rot.apply(np.asarray(v)) for r, v in local.items()}
    lead = 0.3 * np.sin(2 * np.pi * STEP_HZ * t)  # right heel ahead of the pelvis, max at 0.25
    for side, sgn, y in (("r", 1.0, -0.1), ("l", -1.0, 0.1)):
        heel = pelvis + np.stack([sgn * lead, np.full_like(t, y), -1.0 + 0 * t], axis=1)
        tracks[f"{side}heel"] = heel
        tracks[f"{side}toe"] = heel + [0.2, 0.0, 0.0]
        tracks[f"{side}asi"] = pelvis + [0.1, y, 0.0]
    tracks["sacr"] = pelvis - [0.1, 0.0, 0.0]
    labels, cols = [], []
    for role, label in names.items():
        labels.append(prefix + label)
        cols.append(tracks[role])
    for label, track in (extra or {}).items():
        labels.append(label)
        cols.append(track(t))
    pos = np.stack(cols, axis=1).astype(np.float32)
    ds = gaze.from_numpy(
        {"mocap": t}, {"marker": labels, "marker_position": pos}, trial="synthetic"
    )
    ds["time_mocap"].attrs["rate_hz"] = RATE
    return ds, t, pitch


QUALISYS = {
    "lfh": "L_HDF",
    "rfh": "R_HDF",
    "lbh": "L_HDB",
    "rbh": "R_HDB",
    "lheel": "L_HEE",
    "rheel": "R_HEE",
    "ltoe": "L_FM2",
    "rtoe": "R_FM2",
    "lasi": "L_ASIS",
    "rasi": "R_ASIS",
    "sacr": "SACR",
}
BTS = {
    "lheel": "l heel",
    "rheel": "r heel",
    "ltoe": "l met",
    "rtoe": "r met",
    "lasi": "l asis",
    "rasi": "r asis",
    "sacr": "sacrum",
    "top": "head top",
    "lfh": "head left",
    "rfh": "head right",
}


def test_qualisys_preset_with_subject_prefix_and_a_second_object():
    box = {f"box:m{k}": (lambda t, k=k: np.stack([t * 0 + k, t * 0, t * 0], 1)) for k in range(3)}
    ds, t, pitch = walker(QUALISYS, prefix="Anna:", extra=box)
    pts = bodypoints.points(ds)
    assert pts.subject == "Anna" and len(pts.labels) == len(QUALISYS)
    clock, got, how = headpose.head_pitch(ds)
    assert clock == "time_mocap" and how["preset"] == "qualisys" and how["up_axis"] == "Z"
    assert how["markers"] == "Anna:L_HDF/Anna:L_HDB,Anna:R_HDF/Anna:R_HDB"
    np.testing.assert_allclose(got, pitch, atol=2e-6)
    with pytest.raises(ParameterError, match="no subject 'Bob'; subjects .*'Anna', 'box'"):
        bodypoints.points(ds, "Bob")


def test_rigid_body_fit_of_three_arbitrary_head_markers():
    ds, t, pitch = walker(BTS)
    with pytest.raises(SchemaError, match="no head markers of a known set .*--head-markers"):
        headpose.head_pitch(ds)
    clock, got, how = headpose.head_pitch(ds, head_markers="head top,head left,head right")
    assert how["method"] == "rigid body" and how["reference_frame"] == 0
    assert how["rms_fit_m"] < 1e-6
    np.testing.assert_allclose(got, pitch - pitch[0], atol=1e-5)


def test_head_markers_option_forms():
    ds, t, pitch = walker(QUALISYS)
    _, got, how = headpose.head_pitch(ds, head_markers="L_HDF/L_HDB")
    assert how["method"] == "pairs" and how["preset"] == "user"
    np.testing.assert_allclose(got, pitch, atol=2e-6)
    for bad in ("L_HDF,L_HDB", "L_HDF/L_HDB,R_HDF"):
        with pytest.raises(ParameterError, match="FRONT/BACK pairs"):
            headpose.head_pitch(ds, head_markers=bad)
    with pytest.raises(ParameterError, match="no marker 'NOPE'"):
        headpose.head_pitch(ds, head_markers="NOPE/L_HDB")


@pytest.mark.parametrize("names", [QUALISYS, BTS], ids=["qualisys", "bts"])
def test_heel_strikes_for_any_marker_set(names):
    ds, t, _ = walker(names)
    strikes = gait.detect_heel_strikes(ds)
    np.testing.assert_allclose(strikes["right"], [0.25, 1.25, 2.25, 3.25], atol=0.011)
    np.testing.assert_allclose(strikes["left"], [0.75, 1.75, 2.75, 3.75], atol=0.011)
    cycles, used = gait.trial_cycles(ds, source="detect")
    assert used == "detected" and cycles.start.size == 7


def test_foot_markers_option_and_its_errors():
    names = dict(QUALISYS, lheel="LeftHeelThing", rheel="RightHeelThing")
    ds, t, _ = walker(names)
    with pytest.raises(SchemaError, match="no heel markers for both feet.*--foot-markers"):
        gait.detect_heel_strikes(ds)
    strikes = gait.detect_heel_strikes(ds, foot_markers=["LeftHeelThing", "RightHeelThing"])
    np.testing.assert_allclose(strikes["right"], [0.25, 1.25, 2.25, 3.25], atol=0.011)
    with pytest.raises(ParameterError, match="no marker 'L_NOPE'"):
        gait.detect_heel_strikes(ds, foot_markers=["L_NOPE", "RightHeelThing"])


def test_kabsch_matches_scipy_align_vectors_on_the_real_vicon_box():
    ds = read_c3d_trial(DATA / "mocap" / "Vicon.c3d")
    pts = bodypoints.points(ds)
    assert pts.subject == "Daphnee"  # the walker's landmarks, not the box
    box = bodypoints.points(ds, "boite")
    tracks = np.stack([box.track(m) for m in box.labels], axis=1)
    seen = np.all(np.isfinite(tracks), axis=(1, 2))
    frames = np.flatnonzero(seen)[:: max(1, seen.sum() // 40)]
    ref = tracks[frames[0]]
    for i in frames:
        mine = headpose.kabsch(ref, tracks[i])
        theirs, _ = Rotation.align_vectors(tracks[i] - tracks[i].mean(0), ref - ref.mean(0))
        np.testing.assert_allclose(mine, theirs.as_matrix(), atol=1e-9)
    with pytest.raises(SchemaError, match="no head markers of a known set"):
        headpose.head_pitch(ds)


def test_pig_events_reported_against_detected_strikes():
    fitted, result = fit_dataset(read_c3d_trial(PIG))
    import json

    check = json.loads(fitted.attrs["fit_strike_check"])
    assert fitted.attrs["fit_cycle_source"] == "events"
    recorded = gait.strikes_from_events(fitted)
    assert check["n_recorded"] == sum(v.size for v in recorded.values()) == 7
    assert check["n_matched"] + check["missed"] == 7
    assert check["n_matched"] >= 5 and abs(check["mean_offset_s"]) < 0.08
    assert "no eye stream" in fitted.attrs["fit_eye_note"]


def test_bvh_trial_fits_like_a_marker_trial():
    ds = read_bvh_trial(DATA / "bvh" / "walk01.bvh")
    fitted, result = fit_dataset(ds)
    assert fitted.attrs["fit_head_clock"] == "time_bvh"
    assert fitted.attrs["fit_cycle_source"] == "detected"
    assert len(result.fits) >= 4 and np.nanmax(result.rmse_head_deg) < 1.0
    # the heel strikes alternate feet and the walker faces +Z, the way it travels
    feet = list(result.cycles.foot)
    assert all(a != b for a, b in zip(feet[:-1], feet[1:], strict=True))
    head = np.degrees(fitted["head_pitch_bvh"].values)
    assert -5 < np.nanmin(head) and np.nanmax(head) < 25  # walking, not -16..76 deg
    assert math.isfinite(float(fitted.attrs["fit_rmse_head_deg_mean"]))


def test_obstacle_geometry_on_a_bvh_trial_matches_bvhio_head_positions():
    from cgstore.sims.gaze.pipeline import obstacle_geometry

    ds = read_bvh_trial(DATA / "bvh" / "walk01.bvh")
    cycles, _ = gait.trial_cycles(ds)
    obstacle = (0.0, 0.0, 8.0)  # on the floor, 8 m ahead along +Z (BVH: Y up)
    geo = obstacle_geometry(ds, cycles, obstacle)
    head = ds.joint_position.sel(joint="Head").values  # world positions from bvhio
    t = ds.time_bvh.values
    for k, (t0, t1) in enumerate(zip(cycles.start, cycles.end, strict=True)):
        i = int(np.argmin(np.abs(t - (t0 + t1) / 2)))
        d = np.asarray(obstacle) - head[i]
        dist = math.hypot(d[0], d[2])
        assert geo["distance"][k] == pytest.approx(dist, abs=1e-4)
        assert geo["theta_g"][k] == pytest.approx(math.atan2(-d[1], dist), abs=1e-4)
    fitted, result = fit_dataset(ds, obstacle=obstacle)
    assert len(result.fits) == cycles.start.size


def test_bts_style_walker_fits_with_named_head_markers_and_gets_foot_heights():
    ds, t, pitch = walker(BTS)
    fitted, result = fit_dataset(ds, head_markers="head top,head left,head right")
    assert fitted.attrs["fit_cycle_source"] == "detected" and len(result.fits) == 7
    for side in ("left", "right"):
        h = fitted[f"foot_height_{side}"].values  # heel (at -1 m) and toe at the same height
        np.testing.assert_allclose(h, 0.0, atol=1e-6)

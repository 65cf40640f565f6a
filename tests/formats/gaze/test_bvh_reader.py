"""BVH reader/writer: reference positions, per-joint orders, round trips, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cgstore.formats import registry
from cgstore.formats.errors import FormatError
from cgstore.formats.readers import bvh
from cgstore.sims.gaze.skeleton import forward_kinematics
from gaze_format_helpers import DATA
from hypothesis import given, settings
from hypothesis import strategies as st

WALK = DATA / "bvh" / "walk01.bvh"


@pytest.fixture(scope="module")
def walk():
    return bvh.read_bvh_trial(WALK)


def _reference(name: str) -> tuple[list[str], np.ndarray]:
    text = (DATA / "bvh" / name).read_text().splitlines()
    header = [h.strip() for h in text[0].split(",")]
    values = np.array([[float(v) for v in line.split(",")] for line in text[1:] if line.strip()])
    return header, values


def test_world_positions_match_reference_csv(walk):
    header, ref = _reference("walk01_pos.csv")
    assert walk.sizes["time_bvh"] == ref.shape[0] == 101
    for k, name in enumerate(walk.joint.values):
        cols = [header.index(f"{name}.{a}") for a in "xyz"]
        # CSV in file units (cm) with 5 decimals; stored in metres
        np.testing.assert_allclose(walk.joint_position.values[:, k] * 100, ref[:, cols], atol=2e-4)
    np.testing.assert_allclose(walk.time_bvh.values, ref[:, 0], atol=1e-5)
    np.testing.assert_allclose(walk.time_bvh.attrs["rate_hz"], 24.0, rtol=1e-5)


def test_local_rotations_match_reference_csv(walk):
    header, ref = _reference("walk01_rot.csv")
    for k, name in enumerate(walk.joint.values):
        order = str(walk.joint_rotation_order.values[k])
        assert order == "ZXY"
        cols = [header.index(f"{name}.{a.lower()}") for a in order]
        got = np.degrees(walk.joint_rotation.values[:, k])
        np.testing.assert_allclose(got, ref[:, cols], atol=1e-4)


def test_independent_forward_kinematics_agrees_with_bvhio(walk):
    pos, _ = forward_kinematics(walk)
    # bvhio computes in float32 (PyGLM): agreement to a few micrometres
    np.testing.assert_allclose(pos, walk.joint_position.values, atol=5e-6)


MIXED = """HIERARCHY
ROOT Hips
{
  OFFSET 0 100 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT Chest
  {
    OFFSET 0 20 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT Head
    {
      OFFSET 0 30 5
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 10 0
      }
    }
  }
  JOINT Leg
  {
    OFFSET 10 -5 0
    CHANNELS 2 Zrotation Xrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: {frames}
Frame Time: 0.01
{body}
"""


def _mixed(frames: int, rows: int, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    lines = []
    for _ in range(rows):
        v = np.concatenate([rng.normal(0, 5, 3), rng.uniform(-60, 60, 11)])
        lines.append(" ".join(f"{x:.6f}" for x in v))
    return MIXED.replace("{frames}", str(frames)).replace("{body}", "\n".join(lines))


def test_rotation_orders_differ_within_one_file(tmp_path):
    p = tmp_path / "mixed.bvh"
    p.write_text(_mixed(7, 7))
    ds = bvh.read_bvh_trial(p)
    assert list(ds.joint_rotation_order.values) == ["YXZ", "XYZ", "ZYX", "ZX"]
    pos, _ = forward_kinematics(ds)
    np.testing.assert_allclose(pos, ds.joint_position.values, atol=5e-6)
    # a wrong order gives different positions: the check above can fail
    wrong = ds.copy(deep=True)
    wrong["joint_rotation_order"].values[:] = "XYZ"
    wrong["joint_rotation_order"].values[3] = "XZ"
    bad, _ = forward_kinematics(wrong)
    assert np.abs(bad - ds.joint_position.values).max() > 1e-3


def test_writer_round_trip(tmp_path, walk):
    out = tmp_path / "copy.bvh"
    registry.write(out, {"/gaze/walk01": walk})
    back = bvh.read_bvh_trial(out)
    np.testing.assert_allclose(back.joint_rotation.values, walk.joint_rotation.values, atol=1e-7)
    np.testing.assert_allclose(back.joint_position.values, walk.joint_position.values, atol=1e-7)
    np.testing.assert_allclose(back.joint_end_offset.values, walk.joint_end_offset.values)
    assert list(back.joint_channels.values) == list(walk.joint_channels.values)
    with pytest.raises(Exception, match="already exists"):
        registry.write(out, {"/gaze/walk01": walk})


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), frames=st.integers(1, 6))
def test_round_trip_property(tmp_path_factory, seed, frames):
    d = tmp_path_factory.mktemp("bvh")
    src = d / "a.bvh"
    src.write_text(_mixed(frames, frames, seed))
    a = bvh.read_bvh_trial(src)
    dst = d / "b.bvh"
    dst.write_text(bvh.bvh_text(a))
    b = bvh.read_bvh_trial(dst)
    np.testing.assert_allclose(b.joint_rotation.values, a.joint_rotation.values, atol=1e-7)
    np.testing.assert_allclose(b.joint_position.values, a.joint_position.values, atol=1e-7)


ROOT = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "the file is empty"),
        ("\n\n  \n", "the file is empty"),
        ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n", "ends inside the HIERARCHY"),
        (ROOT + "  CHANNELS 3 Xrotation Yrotation\n}\n", "declares 3 channels, lists 2"),
        (ROOT + "  CHANNELS 1 Xrotation\n}\n", "expected a MOTION"),
        ("MOTION\n", "expected 'HIERARCHY'"),
    ],
)
def test_bad_hierarchy(tmp_path, text, message):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(FormatError, match=message):
        bvh.read_bvh_trial(p)


def test_fewer_frames_than_declared_is_refused_not_hung(tmp_path):
    p = tmp_path / "short.bvh"
    p.write_text(_mixed(10, 4))
    with pytest.raises(FormatError, match="declares 10 frames but holds 4 frame lines"):
        bvh.read_bvh_trial(p)


def test_frame_with_wrong_value_count(tmp_path):
    text = _mixed(2, 2).rstrip("\n").rsplit("\n", 1)
    p = tmp_path / "cols.bvh"
    p.write_text(text[0] + "\n" + " ".join(text[1].split()[:-1]) + "\n")
    with pytest.raises(FormatError, match=r"\(frame 1\): 13 values, expected 14"):
        bvh.read_bvh_trial(p)


def test_writer_needs_a_skeleton(tmp_path):
    from cgstore.formats.readers.gaze_csv import read_gaze_table

    p = tmp_path / "e.csv"
    p.write_text("time,eye_pitch\n0,1\n0.1,2\n")
    ds = read_gaze_table(p)
    with pytest.raises(FormatError, match="found 0 datasets with joint_rotation"):
        bvh.write_bvh(Path(tmp_path / "x.bvh"), {"/gaze/e": ds})


def test_bom_crlf_and_gzip_files(tmp_path):
    import gzip

    text = _mixed(3, 3, seed=5)
    plain = tmp_path / "plain.bvh"
    plain.write_text(text)
    ref = bvh.read_bvh_trial(plain)
    bom = tmp_path / "bom.bvh"
    bom.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    gz = tmp_path / "packed.bvh"
    gz.write_bytes(gzip.compress(text.encode()))
    for p in (bom, gz):
        ds = bvh.read_bvh_trial(p)
        np.testing.assert_allclose(ds.joint_position.values, ref.joint_position.values)
        np.testing.assert_allclose(ds.joint_rotation.values, ref.joint_rotation.values)


def test_implausible_height_names_the_units_that_fit(tmp_path, walk):
    """A CMU-style file (unit 1/0.45 inch) read as cm gives a 0.3 m subject: say units=cmu."""
    from cgstore.formats.readers.bvh import LENGTH_UNITS, bvh_text

    assert walk.attrs["up_axis"] == "Y" and walk.attrs["units_check"] == "plausible"
    assert 1.5 < walk.attrs["body_height_m"] < 1.9
    p = tmp_path / "cmu_walk.bvh"
    p.write_text(bvh_text(walk, units="cmu"))
    with pytest.warns(
        UserWarning, match=r"tall in units=cm, outside 0.5-2.5 m; --option .*units=cmu"
    ):
        as_cm = bvh.read_bvh_trial(p)
    assert as_cm.attrs["body_height_m"] == pytest.approx(
        walk.attrs["body_height_m"] / (100 * LENGTH_UNITS["cmu"]), rel=1e-4
    )
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        as_cmu = bvh.read_bvh_trial(p, units="cmu")
    assert as_cmu.attrs["body_height_m"] == pytest.approx(walk.attrs["body_height_m"], rel=1e-4)
    np.testing.assert_allclose(as_cmu.joint_position.values, walk.joint_position.values, atol=1e-5)

"""Eye-tracker CSV exports with damaged text: non-UTF-8 bytes and stray carriage returns.

Issue #13 item 3: one non-UTF-8 byte gave ``UnicodeDecodeError`` (Pupil Labs
reader) and a lone CR gave ``_csv.Error``. Values are compared with pandas
reading the same bytes.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest
from cgstore.formats import registry
from cgstore.formats.errors import FormatError
from cgstore.formats.readers import gaze_csv, pupil_labs
from gaze_format_helpers import DATA

GAZE = DATA / "eye" / "pupil_invisible_gaze.csv"


def _neon_bytes(n: int = 40) -> bytes:
    lines = GAZE.read_bytes().splitlines(keepends=True)
    return b"".join(lines[: n + 1])


def test_neon_export_with_a_latin1_byte_reads_like_pandas(tmp_path):
    raw = _neon_bytes()
    header = raw.split(b"\n", 1)[0]
    # a Windows tool wrote a degree sign (0xB0, not UTF-8) into the header's section id
    bad = raw.replace(header, header.replace(b"section id", b"section id \xb0"), 1)
    p = tmp_path / "gaze.csv"
    p.write_bytes(bad)
    with pytest.raises(UnicodeDecodeError):
        bad.decode("utf-8")
    ds = pupil_labs.read_neon(p, imu=False, blinks=False)
    ref = pd.read_csv(io.BytesIO(bad), encoding="latin-1")
    ns = ref["timestamp [ns]"].to_numpy(np.int64)
    np.testing.assert_allclose(ds.time_eye.values, (ns - ns[0]) * 1e-9, atol=1e-9)
    np.testing.assert_allclose(
        ds.eye_pitch.values, np.radians(-ref["elevation [deg]"].to_numpy()), rtol=1e-6
    )
    assert registry.detect(p).name == "pupil_labs"
    assert len(next(iter(registry.read(p, "pupil_labs", imu=False).values())).time_eye) == 40


def test_stray_carriage_return_is_a_line_end(tmp_path):
    p = tmp_path / "e.csv"
    # CR-LF lines, one old-Mac CR line end, and a CR that splits a row in two
    p.write_bytes(b"time,eye_pitch\r\n0,1\r0.1,2\r\n0.2,3\n")
    ds = gaze_csv.read_gaze_table(p)
    ref = pd.read_csv(p)
    np.testing.assert_allclose(ds.time_eye.values, ref["time"].to_numpy())
    np.testing.assert_allclose(ds.eye_pitch.values, np.radians(ref["eye_pitch"].to_numpy()))


def test_carriage_return_inside_a_row_gives_one_line_naming_the_file(tmp_path):
    p = tmp_path / "e.csv"
    p.write_bytes(b"time,eye_pitch,yaw\n0,1,2\n0.1,2\r,3\n")
    with pytest.raises(FormatError, match=r"e\.csv: line \d has 2 fields, expected 3"):
        gaze_csv.read_gaze_table(p, columns="time=time,eye_pitch=eye_pitch")


def test_pupil_core_with_latin1_byte_and_cr(tmp_path):
    p = tmp_path / "gaze_positions.csv"
    rows = ["gaze_timestamp,confidence,gaze_point_3d_x,gaze_point_3d_y,gaze_point_3d_z,note"]
    rows += [f"{10 + i / 200:.6f},0.9,0,{10 * i},500,x" for i in range(5)]
    raw = ("\r".join(rows) + "\r").encode().replace(b",x\r", b",\xe9\r", 1)
    p.write_bytes(raw)
    ds = next(iter(registry.read(p).values()))
    np.testing.assert_allclose(ds.eye_pitch.values, np.arctan2(10 * np.arange(5), 500))
    np.testing.assert_allclose(ds.time_eye.values, np.arange(5) / 200, atol=1e-9)


def test_repeated_eye_time_stamps_are_counted_and_warned(tmp_path):
    p = tmp_path / "e.csv"
    p.write_text("time,eye_pitch\n0,1\n0.01,2\n0.01,3\n0.02,4\n0.03,5\n0.03,6\n")
    with pytest.warns(UserWarning, match=r"2 repeated time stamps \(first at 0.010000 s\)"):
        ds = gaze_csv.read_gaze_table(p)
    assert ds.time_eye.attrs["n_duplicate_times"] == 2
    assert ds.sizes["time_eye"] == 6  # kept as recorded
    assert pupil_labs.read_neon(GAZE, imu=False, blinks=False).time_eye.attrs[
        "n_duplicate_times"
    ] == int((np.diff(pd.read_csv(GAZE)["timestamp [ns]"].to_numpy()) == 0).sum())

"""Eye-tracker readers: Pupil Labs (real files), BIDS, EyeLink ASC, generic CSV; bad input."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest
from cgstore.formats import registry
from cgstore.formats.errors import FormatError
from cgstore.formats.readers import bids_eyetrack, eyelink_asc, gaze_csv, pupil_labs
from gaze_format_helpers import DATA
from hypothesis import given, settings
from hypothesis import strategies as st

EYE = DATA / "eye"
GAZE = EYE / "pupil_invisible_gaze.csv"


def _csv_columns(path):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    return header, rows


@pytest.fixture(scope="module")
def invisible():
    return pupil_labs.read_neon(GAZE)


def test_pupil_invisible_streams_as_recorded(invisible):
    header, rows = _csv_columns(GAZE)
    ns = np.array([int(r[header.index("timestamp [ns]")]) for r in rows])
    elev = np.array([float(r[header.index("elevation [deg]")]) for r in rows])
    ds = invisible
    assert ds.sizes["time_eye"] == len(rows) == 8567  # no resampling, no dropped rows
    np.testing.assert_allclose(ds.time_eye.values, (ns - ns[0]) * 1e-9, atol=1e-9)
    np.testing.assert_allclose(ds.eye_pitch.values, np.radians(-elev), rtol=1e-6, atol=1e-7)
    # Pupil Invisible: ~249 Hz nominal with dropped samples (gaps recorded, not filled)
    assert 240 < ds.time_eye.attrs["rate_hz"] < 260
    assert ds.time_eye.attrs["n_gaps"] > 0 and ds.time_eye.attrs["max_gap_s"] > 0.01
    np.testing.assert_allclose(ds.time_eye.attrs["duration_s"], 42.964071, atol=1e-6)
    # IMU beside it: ~197 Hz, on the same origin (starts 0.86 s after the first gaze sample)
    assert 190 < ds.time_imu.attrs["rate_hz"] < 205
    np.testing.assert_allclose(ds.time_imu.values[0], 0.860257, atol=1e-6)
    assert ds.time_imu.attrs["time_origin"] == ds.time_eye.attrs["time_origin"]
    assert ds.imu_gyro.dims == ("time_imu", "space")


def test_pupil_blinks_become_events(invisible):
    blinks = (EYE / "pupil_invisible_blinks.csv").read_text().splitlines()[1:]
    assert invisible.sizes["event"] == len(blinks) == 38
    first = blinks[0].split(",")
    np.testing.assert_allclose(invisible.event_duration.values[0], int(first[5]) / 1000, atol=1e-3)
    assert set(invisible.event_label.values) == {"blink"}


def test_pupil_imu_alone_and_registry_detection():
    assert registry.detect(GAZE).name == "pupil_labs"
    datasets = registry.read(EYE / "pupil_invisible_imu.csv")
    ds = next(iter(datasets.values()))
    assert "time_imu" in ds.dims and "time_eye" not in ds.dims
    header, rows = _csv_columns(EYE / "pupil_invisible_imu.csv")
    pitch = np.array([float(r[header.index("pitch [deg]")]) for r in rows])
    np.testing.assert_allclose(ds.imu_pitch.values, np.radians(pitch))


def test_pupil_core_export(tmp_path):
    p = tmp_path / "gaze_positions.csv"
    rows = [
        "gaze_timestamp,world_index,confidence,norm_pos_x,norm_pos_y,"
        "gaze_point_3d_x,gaze_point_3d_y,gaze_point_3d_z"
    ]
    for i in range(5):
        y = [0.0, 100.0, -100.0, 50.0, 0.0][i]
        conf = 0.3 if i == 4 else 0.95
        rows.append(f"{1000.5 + i / 120:.6f},{i},{conf},0.5,0.5,0.0,{y},{1000.0}")
    p.write_text("\n".join(rows) + "\n")
    ds = next(iter(registry.read(p).values()))
    expected = np.arctan2([0, 100, -100, 50], 1000)
    np.testing.assert_allclose(ds.eye_pitch.values[:4], expected, rtol=1e-6)
    assert np.isnan(ds.eye_pitch.values[4])  # below min_confidence: NaN, sample kept
    np.testing.assert_allclose(ds.time_eye.values[-1], 4 / 120, atol=1e-6)


def _bids(tmp_path, *, bom: bool, gz: bool, meta: dict | None = None, rows=None):
    meta = meta or {
        "SamplingFrequency": 500,
        "StartTime": -0.5,
        "Columns": ["timestamp", "x_coordinate", "y_coordinate", "pupil_size"],
        "PhysioType": "eyetrack",
        "Manufacturer": "SR-Research",
        "ScreenResolution": [1920, 1080],
        "ScreenSize": [0.6, 0.3375],
        "ScreenDistance": 0.7,
    }
    rows = rows or [[1000 + 2 * i, 960, 540 + 40 * i, 3000] for i in range(6)]
    rows[3] = [1006, "n/a", "n/a", "n/a"]
    body = "\n".join("\t".join(map(str, r)) for r in rows) + "\n"
    name = "sub-01_task-walk_recording-eye1_physio.tsv" + (".gz" if gz else "")
    p = tmp_path / name
    p.write_bytes(gzip.compress(body.encode()) if gz else body.encode())
    side = bids_eyetrack.sidecar_path(p)
    text = json.dumps(meta)
    side.write_bytes(("\ufeff" + text).encode("utf-8") if bom else text.encode())
    return p


@pytest.mark.parametrize(("bom", "gz"), [(True, True), (False, False), (True, False)])
def test_bids_physio(tmp_path, bom, gz):
    p = _bids(tmp_path, bom=bom, gz=gz)
    assert registry.detect(p).name == "bids_eyetrack"
    ds = next(iter(registry.read(p).values()))
    np.testing.assert_allclose(ds.time_eye.values, -0.5 + np.arange(6) / 500)
    assert ds.time_eye.attrs["rate_hz"] == 500
    dy = (540 + 40 * np.arange(6) - 540) * 0.3375 / 1080
    expected = np.arctan2(dy, 0.7)
    expected[3] = np.nan
    np.testing.assert_allclose(ds.eye_pitch.values, expected, rtol=1e-5, equal_nan=True)
    assert ds.attrs["device"] == "SR-Research"


def test_bids_sidecar_errors(tmp_path):
    p = _bids(tmp_path, bom=False, gz=False)
    bids_eyetrack.sidecar_path(p).write_text(json.dumps({"SamplingFrequency": 500}))
    with pytest.raises(FormatError, match="missing required key.*StartTime, Columns"):
        bids_eyetrack.read_physio(p)
    bids_eyetrack.sidecar_path(p).unlink()
    with pytest.raises(FormatError, match="sidecar .*_physio.json is missing"):
        bids_eyetrack.read_physio(p)


ASC = """** CONVERTED FROM D:\\rec.edf using edfapi 4.2
** DATE: Tue Mar  1 10:00:00 2022
MSG\t100000 DISPLAY_COORDS 0 0 1023 767
START\t100000 \tLEFT\tSAMPLES\tEVENTS
SAMPLES\tGAZE\tLEFT\tRATE\t 500.00\tTRACKING\tCR\tFILTER\t2
100000\t  512.0\t  384.0\t 1000.0\t...
100002\t  512.0\t  484.0\t 1001.0\t...
SBLINK L 100004
100004\t   .\t   .\t    0.0\t...
100006\t   .\t   .\t    0.0\t...
EBLINK L 100004 100006 4
MSG\t100007 TRIALID 1
100010\t  612.0\t  284.0\t 1002.0\t...
EFIX L 100000 100002 4 512.0 434.0 1000
END\t100010 \tSAMPLES\tEVENTS\tRES\t 38.0\t 35.0
"""


def test_eyelink_asc(tmp_path):
    p = tmp_path / "rec.asc"
    p.write_text(ASC)
    assert registry.detect(p).name == "eyelink_asc"
    ds = eyelink_asc.read_eyelink(p, screen_distance_m=0.6, screen_size_m="0.4,0.3")
    np.testing.assert_allclose(ds.time_eye.values, [0, 0.002, 0.004, 0.006, 0.010])
    assert ds.time_eye.attrs["rate_hz"] == 500 and ds.time_eye.attrs["n_gaps"] == 1
    assert np.isnan(ds.gaze_x.values[2:4]).all()  # '.' -> NaN, rows kept
    expected = np.arctan2((484 - 384) * 0.3 / 768, 0.6)
    np.testing.assert_allclose(ds.eye_pitch.values[1], expected, rtol=1e-6)
    labels = list(ds.event_label.values)
    assert "blink" in labels and "fixation" in labels and "TRIALID 1" in labels
    blink = labels.index("blink")
    # inclusive, as the file says (EBLINK 100004 100006 4: three samples at 500 Hz, 4 ms)
    np.testing.assert_allclose(ds.event_duration.values[blink], 0.004)


def test_eyelink_bad_sample(tmp_path):
    p = tmp_path / "bad.asc"
    p.write_text(ASC.replace("100002\t  512.0\t  484.0", "100002\t  512.0\t  x84.0"))
    with pytest.raises(
        FormatError, match="line 7: column gaze_y: expected a number or '.', found 'x84.0'"
    ):
        eyelink_asc.read_eyelink(p)


def test_generic_csv_column_map_and_gaps(tmp_path):
    p = tmp_path / "tracker.csv"
    # 60 Hz with a 0.5 s gap and an empty field (a blink): kept as recorded
    t = [0, 16.667, 33.333, 533.333, 550.0]
    elev = ["10", "12", "", "-5", "0"]
    rows = ["t_ms;elev;yaw"] + [f"{v};{e};1" for v, e in zip(t, elev, strict=True)]
    p.write_text("\ufeff" + "\n".join(rows) + "\n")
    ds = gaze_csv.read_gaze_table(
        p, columns="time=t_ms,eye_elevation=elev,eye_yaw=yaw", time_unit="ms", rate_hz="60"
    )
    np.testing.assert_allclose(ds.time_eye.values, np.asarray(t) / 1000)
    np.testing.assert_allclose(
        ds.eye_pitch.values, -np.radians([10, 12, np.nan, -5, 0]), rtol=1e-6, equal_nan=True
    )
    assert ds.time_eye.attrs["n_gaps"] == 1
    np.testing.assert_allclose(ds.time_eye.attrs["max_gap_s"], 0.5)


@pytest.mark.parametrize(
    ("text", "options", "message"),
    [
        ("time,x\n0,1\n", {}, r"missing required column\(s\) 'eye_pitch'; found: 'time', 'x'"),
        ("time,eye_pitch\n0,1\n1,x\n", {}, "'eye_pitch', line 3: expected a number, found 'x'"),
        ("time,eye_pitch\n1,1\n0,1\n", {}, "time goes backwards at sample 1"),
        ("time,eye_pitch\n0,1,3\n", {}, "line 2 has 3 fields, expected 2"),
        ("", {}, "the file is empty"),
        ("a,b\n0,1\n", {"columns": "time=a"}, "needs 'eye_pitch' or 'eye_elevation'"),
        ("a,b\n0,1\n", {"columns": "time=a,eye_pitch=b", "time_unit": "h"}, "time unit 'h'"),
    ],
)
def test_generic_csv_errors(tmp_path, text, options, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(FormatError, match=message):
        gaze_csv.read_gaze_table(p, **options)


def test_pupil_missing_columns(tmp_path):
    p = tmp_path / "gaze.csv"
    p.write_text("timestamp [ns],elevation [deg]\n1,2\n")
    with pytest.raises(FormatError, match=r"missing required column\(s\) 'azimuth \[deg\]'"):
        pupil_labs.read_neon(p, imu=False, blinks=False)


@settings(max_examples=25, deadline=None)
@given(
    values=st.lists(st.floats(-80, 80, allow_nan=False), min_size=1, max_size=30),
    dt=st.floats(1e-3, 0.1),
)
def test_generic_csv_property(tmp_path_factory, values, dt):
    p = tmp_path_factory.mktemp("csv") / "e.csv"
    p.write_text("time,eye_pitch\n" + "".join(f"{i * dt!r},{v!r}\n" for i, v in enumerate(values)))
    ds = gaze_csv.read_gaze_table(p)
    np.testing.assert_allclose(ds.eye_pitch.values, np.radians(values), rtol=1e-6, atol=1e-6)
    expected = np.arange(len(values)) * dt
    np.testing.assert_allclose(ds.time_eye.values, expected, rtol=1e-9, atol=1e-12)


def test_eyelink_binocular(tmp_path):
    text = (
        "** CONVERTED FROM x.edf\n"
        "MSG\t5000 DISPLAY_COORDS 0 0 1919 1079\n"
        "START\t5000 \tLEFT\tRIGHT\tSAMPLES\tEVENTS\n"
        "SAMPLES\tGAZE\tLEFT\tRIGHT\tRATE\t1000.00\tTRACKING\tCR\n"
        "5000\t 960.0\t 540.0\t 900.0\t 970.0\t 640.0\t 910.0\t.....\n"
        "5001\t 960.0\t 600.0\t 900.0\t   .\t   .\t   0.0\t.....\n"
        "5002\t 961.0\t 660.0\t 900.0\t 971.0\t 760.0\t 910.0\t.....\n"
    )
    p = tmp_path / "bino.asc"
    p.write_text(text)
    ds = eyelink_asc.read_eyelink(
        p, screen_distance_m=0.65, screen_size_m=[0.53, 0.30], eye="right"
    )
    assert ds.attrs["recorded_eyes"] == "left,right"
    np.testing.assert_allclose(ds.gaze_y_left.values, [540, 600, 660])
    assert np.isnan(ds.gaze_x_right.values[1])
    expected = np.arctan2((760 - 540) * 0.30 / 1080, np.hypot(0.65, (971 - 960) * 0.53 / 1920))
    np.testing.assert_allclose(ds.eye_pitch.values[2], expected, rtol=1e-6)
    assert np.isnan(ds.eye_pitch.values[1])  # the right eye was lost in that sample
    assert ds.time_eye.attrs["rate_hz"] == 1000.0


def test_pupil_core_keeps_per_eye_columns_and_binocular_flags(tmp_path):
    import pandas as pd

    header = (
        "gaze_timestamp,world_index,confidence,norm_pos_x,norm_pos_y,base_data,"
        "gaze_point_3d_x,gaze_point_3d_y,gaze_point_3d_z,"
        + ",".join(f"eye_center{k}_3d_{a},gaze_normal{k}_{a}" for k in (0, 1) for a in "xyz")
    )
    rng = np.random.default_rng(2)
    rows = []
    kinds = ["0 1", "0", "1", "0 1", "0 1"]
    for i, kind in enumerate(kinds):
        base = " ".join(f"{100 + i / 120:.4f}-{e}" for e in kind.split())
        vals = [f"{100 + i / 120:.6f}", str(i), "0.9", "0.5", "0.5", base, "1", "20", "500"]
        for k in (0, 1):
            for _ in "xyz":
                if str(k) in kind.split():
                    vals += [f"{rng.normal(20, 5):.4f}", f"{rng.normal(0, 0.3):.5f}"]
                else:
                    vals += ["", ""]
        rows.append(",".join(vals))
    p = tmp_path / "gaze_positions.csv"
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    ds = pupil_labs.read_core(p)
    ref = pd.read_csv(p)
    assert ds.gaze_eyes.values.tolist() == [3, 1, 2, 3, 3]
    for k in (0, 1):
        normal = ref[[f"gaze_normal{k}_{a}" for a in "xyz"]].to_numpy()
        np.testing.assert_allclose(ds[f"eye{k}_gaze_normal"].values, normal, equal_nan=True)
        centre = ref[[f"eye_center{k}_3d_{a}" for a in "xyz"]].to_numpy() / 1000
        np.testing.assert_allclose(ds[f"eye{k}_center"].values, centre, equal_nan=True)
        pitch = np.arctan2(normal[:, 1], np.hypot(normal[:, 0], normal[:, 2]))
        np.testing.assert_allclose(ds[f"eye_pitch_eye{k}"].values, pitch, equal_nan=True)
    assert np.isnan(ds.eye_pitch_eye1.values[1]) and np.isnan(ds.eye_pitch_eye0.values[2])

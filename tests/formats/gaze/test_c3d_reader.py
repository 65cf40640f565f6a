"""C3D reader: real files through both backends, fallback, time convention, bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import registry, store
from cgstore.formats.errors import FormatError
from cgstore.formats.readers import c3d as c3d_reader
from gaze_format_helpers import DATA, write_mips_c3d
from hypothesis import given, settings
from hypothesis import strategies as st

MOCAP = DATA / "mocap"
PIG = MOCAP / "PiG_Motion-FlatFoot-Full.c3d"
INTEL = MOCAP / "Eb015pi.c3d"
DEC = MOCAP / "Eb015vr.c3d"


@pytest.fixture(scope="module")
def pig() -> xr.Dataset:
    return c3d_reader.read_c3d_trial(PIG)


def test_intel_and_dec_encodings_agree():
    a = c3d_reader.read_c3d_trial(INTEL)
    b = c3d_reader.read_c3d_trial(DEC)
    pa, pb = a.marker_position.values, b.marker_position.values
    assert np.array_equal(np.isnan(pa), np.isnan(pb))
    assert np.nanmax(np.abs(pa - pb)) < 1e-6  # metres: 1e-3 mm (they agree to ~2e-4 mm)
    np.testing.assert_allclose(a.analog_value.values, b.analog_value.values, atol=1e-3)
    assert list(a.marker.values) == list(b.marker.values)
    assert a.sizes["marker"] == 26 and a.sizes["analog"] == 16


@pytest.mark.parametrize("path", [PIG, INTEL, DEC], ids=lambda p: p.name)
def test_backends_agree_after_normalisation(path):
    a = c3d_reader.read_c3d_trial(path, backend="ezc3d")
    b = c3d_reader.read_c3d_trial(path, backend="c3d")
    assert "ezc3d" in a.attrs["reader"] and "c3d 0" in b.attrs["reader"]
    pa, pb = a.marker_position.values, b.marker_position.values
    # c3d reports zeros for missing markers, ezc3d NaN: both must come out NaN
    assert np.array_equal(np.isnan(pa), np.isnan(pb))
    np.testing.assert_allclose(pa, pb, atol=1e-6, equal_nan=True)
    ra, rb = a.marker_residual.values, b.marker_residual.values
    assert np.array_equal(np.isnan(ra), np.isnan(rb))
    np.testing.assert_allclose(ra, rb, rtol=1e-5, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(a.analog_value.values, b.analog_value.values)
    np.testing.assert_allclose(a.event_time.values, b.event_time.values)
    assert a.time_mocap.attrs["first_frame"] == b.time_mocap.attrs["first_frame"]


def test_missing_markers_are_nan_not_zero(pig):
    pos = pig.marker_position.sel(marker="LFHD").values
    missing = np.isnan(pos).all(axis=1)
    assert missing.sum() == 30  # LFHD is missing in 30 frames of this trial
    assert not np.any(np.all(pos == 0, axis=1))
    assert np.isnan(pig.marker_residual.sel(marker="LFHD").values[missing]).all()
    # positions in metres (file in mm): the head is ~1.4 m above the floor
    assert 1.3 < np.nanmean(pig.marker_position.sel(marker="RFHD", space=2).values) < 1.6


def test_rates_durations_and_time_convention(pig):
    assert pig.time_mocap.attrs["rate_hz"] == 100.0
    assert pig.sizes["time_mocap"] == 315 and pig.sizes["time_analog"] == 3150
    assert pig.time_analog.attrs["rate_hz"] == 1000.0
    np.testing.assert_allclose(pig.time_mocap.values[[0, -1]], [0.0, 3.14])
    np.testing.assert_allclose(pig.time_analog.values[-1], 3.149)
    # TRIAL:ACTUAL_START_FIELD = 148 (1-based); ezc3d's header says 147 (0-based)
    assert pig.time_mocap.attrs["first_frame"] == 148
    np.testing.assert_allclose(pig.time_mocap.attrs["time_origin_s"], 1.47)
    # EVENT:TIMES are capture times: the first Foot Off is at 1.53 s = frame 154 -> 0.06 s
    strikes = pig.event_time.values[pig.event_label.values == "Foot Strike"]
    assert strikes.size == 7 and pig.sizes["event"] == 12
    assert np.all((strikes >= 0) & (strikes <= pig.time_mocap.values[-1]))
    np.testing.assert_allclose(pig.event_time.values[0], 0.06, atol=1e-6)
    assert set(pig.event_context.values) == {"Left", "Right"}
    # model outputs (angles, forces...) are not markers
    assert "LKneeAngles" in pig.attrs["skipped_points"]
    assert "LKneeAngles" not in list(pig.marker.values)


def test_header_events_when_no_event_group():
    ds = c3d_reader.read_c3d_trial(INTEL)
    assert list(ds.event_label.values) == ["RIC", "RHS", "RTO"]
    np.testing.assert_allclose(ds.event_time.values, [2.72, 5.40, 7.32], atol=1e-5)


def test_mips_file_falls_back_to_c3d_package(tmp_path):
    rng = np.random.default_rng(3)
    pts = rng.normal(0, 400, (12, 3, 3))
    pts[4, 1] = np.nan
    path = tmp_path / "sgi.c3d"
    write_mips_c3d(path, pts, ["HEAD", "LHEE", "RHEE"], 120.0, first_frame=11)
    with pytest.raises(FormatError, match="ezc3d cannot read it.*MIPS"):
        c3d_reader.read_c3d_trial(path, backend="ezc3d")
    ds = c3d_reader.read_c3d_trial(path)
    assert "c3d 0" in ds.attrs["reader"]
    np.testing.assert_allclose(ds.marker_position.values * 1000, pts, atol=1e-3)
    assert np.isnan(ds.marker_position.values[4, 1]).all()
    assert ds.time_mocap.attrs["first_frame"] == 11
    np.testing.assert_allclose(ds.time_mocap.attrs["time_origin_s"], 10 / 120.0)


def test_truncated_parameter_section_is_refused_without_hanging(tmp_path):
    """ezc3d 1.7 loops forever on this file; the header check must refuse it first."""
    bad = tmp_path / "cut.c3d"
    bad.write_bytes(PIG.read_bytes()[:3000])
    code = (
        "from formats.readers.c3d import read_c3d_trial\n"
        "from formats.errors import FormatError\n"
        f"try:\n    read_c3d_trial({str(bad)!r})\nexcept FormatError as e:\n    print('ERR', e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[3],
    )
    assert "ERR" in out.stdout and "truncated C3D file: the parameter section" in out.stdout


def test_truncated_data_section_is_refused(tmp_path):
    bad = tmp_path / "short.c3d"
    bad.write_bytes(PIG.read_bytes()[:100_000])
    with pytest.raises(FormatError, match=r"announces 315 frames .* \(\d+ complete frames\)"):
        c3d_reader.read_c3d_trial(bad)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "truncated or not a C3D file: 0 bytes"),
        (b"\x02\x51" + b"\x00" * 600, "not a C3D file: byte 2 is 0x51"),
        (b"\x02\x50" + b"\x00" * 510, "parameter section .* is missing"),
    ],
)
def test_not_c3d(tmp_path, content, message):
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(content)
    with pytest.raises(FormatError, match=message):
        c3d_reader.read_c3d_trial(bad)


def test_registry_detects_c3d_and_store_round_trip(tmp_path):
    assert registry.detect(INTEL).name == "c3d"
    datasets = registry.read(INTEL)
    assert list(datasets) == ["/gaze/Eb015pi"]
    out = tmp_path / "trial.h5"
    store.write_datasets(out, datasets)
    back = xr.open_dataset(out, group="/gaze/Eb015pi", engine="h5netcdf")
    ds = datasets["/gaze/Eb015pi"]
    np.testing.assert_array_equal(back.marker_position.values, ds.marker_position.values)
    np.testing.assert_array_equal(back.analog_value.values, ds.analog_value.values)
    assert list(back.marker.values) == list(ds.marker.values)
    assert back.time_mocap.attrs["first_frame"] == 1
    via_backend = store.open_dataset(out, "/gaze/Eb015pi")
    assert via_backend.sizes["time_analog"] == 1800


def test_c3d_with_eye_file_one_trial_each_stream_on_its_clock(tmp_path):
    eye = DATA / "eye" / "pupil_invisible_gaze.csv"
    datasets = registry.read(PIG, eye=str(eye), eye_offset=0.25)
    (group, ds) = next(iter(datasets.items()))
    assert group == "/gaze/PiG_Motion-FlatFoot-Full"
    for dim in ("time_mocap", "time_analog", "time_eye", "time_imu"):
        assert dim in ds.dims
    assert ds.time_eye.attrs["rate_hz"] > 200 and ds.time_mocap.attrs["rate_hz"] == 100.0
    np.testing.assert_allclose(ds.time_eye.values[0], 0.25)
    # events of both files, sorted by time
    labels = set(ds.event_label.values)
    assert {"Foot Strike", "Foot Off", "blink"} <= labels
    assert np.all(np.diff(ds.event_time.values) >= 0)
    assert "pupil_invisible_gaze.csv" in ds.attrs["source_file"]
    out = tmp_path / "store.h5"
    store.write_datasets(out, datasets)
    back = xr.open_dataset(out, group=group, engine="h5netcdf")
    assert back.sizes["time_eye"] == ds.sizes["time_eye"] == 8567
    assert back.sizes["time_mocap"] == 315


@settings(max_examples=20, deadline=None)
@given(
    frames=st.integers(1, 8),
    markers=st.integers(1, 4),
    seed=st.integers(0, 2**16),
    rate=st.sampled_from([50.0, 100.0, 120.0, 240.0]),
)
def test_mips_round_trip_property(tmp_path_factory, frames, markers, seed, rate):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-2000, 2000, (frames, markers, 3))
    pts[rng.random((frames, markers)) < 0.3] = np.nan
    res = rng.integers(0, 128, (frames, markers))
    path = tmp_path_factory.mktemp("mips") / "t.c3d"
    write_mips_c3d(path, pts, [f"M{i}" for i in range(markers)], rate, residual_bytes=res)
    ds = c3d_reader.read_c3d_trial(path)
    np.testing.assert_allclose(ds.marker_position.values * 1000, pts, rtol=1e-6, atol=1e-3)
    expected_res = np.where(np.isnan(pts[..., 0]), np.nan, res * 1e-3)  # |scale| = 1, mm -> m
    np.testing.assert_allclose(ds.marker_residual.values, expected_res, atol=1e-9)
    np.testing.assert_allclose(ds.time_mocap.values, np.arange(frames) / rate)


@pytest.mark.parametrize("path", [PIG, INTEL], ids=lambda p: p.name)
def test_c3d_writer_round_trip_read_by_both_libraries(tmp_path, path):
    src = registry.read(path)
    ds = next(iter(src.values()))
    out = tmp_path / "copy.c3d"
    registry.write(out, src)
    for backend in ("ezc3d", "c3d"):
        back = c3d_reader.read_c3d_trial(out, backend=backend)
        a, b = ds.marker_position.values, back.marker_position.values
        assert np.array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(b, a, atol=1e-6, equal_nan=True)
        np.testing.assert_allclose(back.analog_value.values, ds.analog_value.values, rtol=1e-6)
        np.testing.assert_allclose(back.event_time.values, ds.event_time.values, atol=1e-5)
        assert list(back.event_label.values) == list(ds.event_label.values)
        assert back.time_mocap.attrs["first_frame"] == ds.time_mocap.attrs["first_frame"]
        assert back.time_analog.attrs["rate_hz"] == ds.time_analog.attrs["rate_hz"]
    with pytest.raises(Exception, match="already exists"):
        registry.write(out, src)


def test_c3d_writer_needs_markers(tmp_path):
    from cgstore.formats.readers.gaze_csv import read_gaze_table

    p = tmp_path / "e.csv"
    p.write_text("time,eye_pitch\n0,1\n0.1,2\n")
    with pytest.raises(FormatError, match="found 0 datasets with marker_position"):
        registry.write(tmp_path / "x.c3d", {"/gaze/e": read_gaze_table(p)})


def test_malformed_parameter_section_is_read_by_the_c3d_package(tmp_path):
    """ezc3d 1.7 loops forever or crashes (SIGSEGV) on damaged parameter records."""
    raw = bytearray(INTEL.read_bytes())
    assert raw[3083:3087] == b"USED"  # a USED parameter; byte 3093 is its description length
    raw[3093] = 239  # a description far longer than its record
    bad = tmp_path / "desc.c3d"
    bad.write_bytes(bytes(raw))
    with pytest.raises(FormatError, match=r"description longer than its record\); ezc3d would"):
        c3d_reader.read_c3d_trial(bad, backend="ezc3d")
    ds = c3d_reader.read_c3d_trial(bad)
    assert "c3d 0" in ds.attrs["reader"]
    ref = c3d_reader.read_c3d_trial(INTEL)
    np.testing.assert_allclose(ds.marker_position.values, ref.marker_position.values, atol=1e-6)


def test_damaged_record_name_gives_a_format_error(tmp_path):
    raw = bytearray(INTEL.read_bytes())
    raw[2831] = 0x9B
    bad = tmp_path / "name.c3d"
    bad.write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="cannot be read as C3D .*is not printable ASCII"):
        c3d_reader.read_c3d_trial(bad)


def test_corrupted_parameter_sections_never_crash_or_hang(tmp_path):
    """Seeded corruptions of real files' parameter sections: a dataset or a FormatError.

    Run in a child process: before the parameter checks, ezc3d crashed the
    interpreter (SIGSEGV) or looped forever on several of these.
    """
    rng = np.random.default_rng(7)
    paths = []
    for i in range(24):
        raw = bytearray((INTEL, DEC, PIG)[i % 3].read_bytes())
        blocks = raw[512 + 2]
        for _ in range(int(rng.integers(1, 6))):
            raw[int(rng.integers(516, 512 * (1 + blocks)))] = int(rng.integers(0, 256))
        p = tmp_path / f"c{i}.c3d"
        p.write_bytes(bytes(raw))
        paths.append(str(p))
    code = (
        "import sys\n"
        "from formats.readers.c3d import read_c3d_trial\n"
        "from formats.errors import FormatError\n"
        "for p in sys.argv[1:]:\n"
        "    try:\n"
        "        read_c3d_trial(p); print('ok', flush=True)\n"
        "    except FormatError:\n"
        "        print('FormatError', flush=True)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, *paths],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).resolve().parents[3],
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.split()
    assert len(lines) == len(paths) and set(lines) <= {"ok", "FormatError"}


def test_force_platforms_are_stored_per_platform(tmp_path):
    """PiG's two type-2 plates: force = the plate's own Fx, Fy, Fz channels; COP on the plate."""
    import xarray as xr

    ds = c3d_reader.read_c3d_trial(PIG)
    assert ds.platform_force.dims == ("time_analog", "platform", "space")
    assert ds.platform_force.shape == (3150, 2, 3) and ds.platform_force.attrs["units"] == "N"
    a = ds.analog_value.values
    labels = [str(x) for x in ds.analog.values]
    for k in range(2):
        for j, axis in enumerate("xyz"):
            raw = a[:, labels.index(f"F{axis}{k + 1}")]
            np.testing.assert_allclose(np.abs(ds.platform_force.values[:, k, j]), np.abs(raw))
        loaded = np.abs(ds.platform_force.values[:, k, 2]) > 50
        assert loaded.sum() > 100
        cop = ds.platform_cop.values[loaded, k, :2]
        corners = ds.platform_corners.values[k, :, :2]
        inside = np.all((cop >= corners.min(0) - 0.02) & (cop <= corners.max(0) + 0.02), axis=1)
        assert inside.mean() > 0.95  # (COP is noisy at the plate's edge at heel contact)
    out = tmp_path / "pig.h5"
    registry.write(out, c3d_reader.read_c3d(PIG))
    back = xr.open_dataset(out, group="/gaze/PiG_Motion-FlatFoot-Full", engine="cgstore")
    np.testing.assert_allclose(back.platform_moment.values, ds.platform_moment.values)
    assert back.platform_moment.attrs["units"] == "N m"
    back.close()


def test_eye_stream_aligned_by_a_shared_event_and_partial_overlap_warned(tmp_path):
    lines = ["** CONVERTED FROM x.edf", "START\t5000 \tLEFT\tSAMPLES\tEVENTS"]
    lines.append("SAMPLES\tGAZE\tLEFT\tRATE\t 500.00\tTRACKING\tCR")
    for i in range(500):  # 1 s of samples
        lines.append(f"{5000 + 2 * i}\t  512.0\t  384.0\t 1000.0\t...")
        if i == 100:
            lines.append("MSG\t5200 Foot Strike")
    lines.append("END\t5998 \tSAMPLES\tEVENTS")
    eye = tmp_path / "eye.asc"
    eye.write_text("\n".join(lines) + "\n")
    mocap = c3d_reader.read_c3d_trial(PIG)
    first = float(mocap.event_time.values[list(mocap.event_label.values).index("Foot Strike")])
    start = first - 0.2  # the eye's Foot Strike is 0.2 s after its first sample
    both = min(mocap.time_mocap.values[-1], start + 0.998) - max(0.0, start)
    message = f"eye.asc time_eye overlaps the motion capture for {both:.2f} s of 3.14 s"
    with pytest.warns(UserWarning, match=message):
        ds = c3d_reader.read_c3d_trial(PIG, eye=str(eye), align_event="foot strike")
    np.testing.assert_allclose(ds.time_eye.values[0], start, atol=1e-9)
    assert message in ds.attrs["stream_overlap"]
    with pytest.raises(FormatError, match="no event 'TRIGGER' to align the streams by"):
        c3d_reader.read_c3d_trial(PIG, eye=str(eye), align_event="TRIGGER")

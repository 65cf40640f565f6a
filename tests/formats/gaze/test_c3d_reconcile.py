"""C3D files whose header and parameters disagree, analog-only files: reconciled or refused.

Issue #13 item 5 and #16: a header ``data_start`` word of 0 (markers were
off by up to 2.5 m), ``POINT:FRAMES`` of -1 or 32767 (one extra frame), a
parameter-section header that undercounts its blocks (the ANALOG group was
lost), analog-only files with empty ``ANALOG:SCALE``/``OFFSET`` (ezc3d
segfaulted). ezc3d may crash on damaged files, so every read of a damaged
file runs in a child process; values are compared with the undamaged file.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gaze_format_helpers import DATA, c3d_parameter_offset

EB = DATA / "mocap" / "Eb015pi.c3d"

CHILD = """
import json, sys, warnings
import numpy as np
from cgstore.formats.readers.c3d import read_c3d_trial
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    ds = read_c3d_trial(sys.argv[1], backend=sys.argv[2])
out = {k: ds[k].values for k in ("marker_position", "analog_value") if k in ds}
np.savez(sys.argv[3], **out)
print(json.dumps({
    "sizes": dict(ds.sizes), "notes": ds.attrs.get("c3d_notes", ""),
    "analog": [str(a) for a in ds["analog"].values] if "analog" in ds else [],
    "analog_units": [str(a) for a in ds["analog_units"].values] if "analog" in ds else [],
    "reader": ds.attrs["reader"], "warnings": [str(w.message) for w in caught],
}))
"""


def read_in_child(path: Path, tmp_path: Path, backend: str = "auto"):
    """``(returncode, report or stderr, arrays)`` of reading ``path`` in a child process."""
    out = tmp_path / f"{path.stem}-{backend}.npz"
    res = subprocess.run(
        [sys.executable, "-c", CHILD, str(path), backend, str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if res.returncode != 0:
        return res.returncode, res.stderr.strip().splitlines()[-1] if res.stderr else "", {}
    arrays = dict(np.load(out))
    return 0, json.loads(res.stdout.strip().splitlines()[-1]), arrays


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    rc, report, arrays = read_in_child(EB, tmp_path_factory.mktemp("ref"))
    assert rc == 0 and report["notes"] == ""
    return report, arrays


def _mutated(tmp_path: Path, name: str, edit) -> Path:
    raw = bytearray(EB.read_bytes())
    edit(raw)
    p = tmp_path / f"{name}.c3d"
    p.write_bytes(bytes(raw))
    return p


@pytest.mark.parametrize("backend", ["auto", "c3d", "ezc3d"])
def test_header_data_start_zero_is_read_from_point_data_start(tmp_path, reference, backend):
    p = _mutated(tmp_path, "ds0", lambda raw: struct.pack_into("<H", raw, 16, 0))
    rc, report, arrays = read_in_child(p, tmp_path, backend)
    assert rc == 0, report
    assert "header word 9 (data start) is 0, POINT:DATA_START is 11" in report["notes"]
    assert any("POINT:DATA_START is 11" in w for w in report["warnings"])
    ref = reference[1]
    assert arrays["marker_position"].shape == ref["marker_position"].shape == (450, 26, 3)
    np.testing.assert_allclose(
        arrays["marker_position"], ref["marker_position"], atol=1e-6, equal_nan=True
    )
    np.testing.assert_allclose(arrays["analog_value"], ref["analog_value"], rtol=1e-6)


@pytest.mark.parametrize("frames", [-1, 32767, 449])
def test_point_frames_disagreeing_with_the_header_is_refused(tmp_path, frames):
    off, typ, _ = c3d_parameter_offset(EB.read_bytes(), "POINT", "FRAMES")
    assert typ == 2
    p = _mutated(tmp_path, f"frames{frames}", lambda raw: struct.pack_into("<h", raw, off, frames))
    for backend in ("auto", "ezc3d", "c3d"):
        rc, err, _ = read_in_child(p, tmp_path, backend)
        assert rc == 1, err
        assert f"POINT:FRAMES is {frames & 0xFFFF} (the C3D frame count, read unsigned)" in err
        assert "frame range 1-450 holds 450 frames" in err and p.name in err


def test_undercounted_parameter_blocks_keep_the_analog_group(tmp_path, reference):
    pblock = EB.read_bytes()[0]
    p = _mutated(tmp_path, "undercount", lambda raw: raw.__setitem__((pblock - 1) * 512 + 2, 3))
    rc, report, arrays = read_in_child(p, tmp_path)
    assert rc == 0, report
    assert "declares 3 blocks, its records run into block 9 of 9" in report["notes"]
    ref_report, ref = reference
    assert report["analog"] == ref_report["analog"] and not report["analog"][0].startswith(
        "analog_"
    )
    assert report["analog_units"] == ref_report["analog_units"]
    # GEN_SCALE and per-channel scales applied: the same values and signs as the intact file
    np.testing.assert_allclose(arrays["analog_value"], ref["analog_value"], rtol=1e-6)
    np.testing.assert_allclose(
        arrays["marker_position"], ref["marker_position"], atol=1e-6, equal_nan=True
    )


def test_analog_only_file_from_py_c3d_never_crashes(tmp_path):
    import c3d

    writer = c3d.Writer(point_rate=100, analog_rate=1000)
    expected = []
    for i in range(6):
        block = (np.arange(20, dtype=np.float32).reshape(2, 10) + 10 * i) / 4
        expected.append(block)
        writer.add_frames([(np.zeros((0, 5), np.float32), block)])
    p = tmp_path / "analog_only.c3d"
    with open(p, "wb") as fh, pytest.warns(UserWarning):
        writer.write(fh)
    rc, report, arrays = read_in_child(p, tmp_path)
    assert rc == 0, report
    assert report["sizes"]["marker"] == 0 and report["sizes"]["analog"] == 2
    assert report["reader"].startswith("cgstore.formats.readers.c3d (c3d")
    np.testing.assert_allclose(arrays["analog_value"], np.concatenate(expected, axis=1).T)
    rc, err, _ = read_in_child(p, tmp_path, "ezc3d")
    assert rc == 1 and "ANALOG:SCALE and ANALOG:OFFSET empty" in err  # refused, not SIGSEGV


def test_kistler_analog_only_with_force_platforms_reads(tmp_path):
    rc, report, arrays = read_in_child(DATA / "mocap" / "Kistler.c3d", tmp_path)
    assert rc == 0, report
    assert report["sizes"]["time_analog"] == 3969 * 10 and report["sizes"]["analog"] == 16
    assert report["sizes"]["platform"] == 2  # the two Kistler plates, computed by ezc3d
    code = (
        "import ezc3d, numpy as np, sys; c = ezc3d.c3d(sys.argv[1]);"
        "np.save(sys.argv[2], np.asarray(c['data']['analogs'])[0].T)"
    )
    ref = tmp_path / "kistler_ezc3d.npy"
    res = subprocess.run(
        [sys.executable, "-c", code, str(DATA / "mocap" / "Kistler.c3d"), str(ref)],
        capture_output=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    np.testing.assert_allclose(arrays["analog_value"], np.load(ref), rtol=1e-5, atol=1e-6)


def test_duplicate_marker_labels_are_renamed_with_a_warning(tmp_path):
    from cgstore.formats.readers import c3d as c3d_reader
    from gaze_format_helpers import write_mips_c3d

    rng = np.random.default_rng(5)
    pts = rng.normal(0, 300, (8, 3, 3))
    path = tmp_path / "dup.c3d"
    write_mips_c3d(path, pts, ["RFOO", "LHEE", "RFOO"], 100.0)
    with pytest.warns(UserWarning, match="duplicate marker labels renamed: RFOO -> RFOO_2"):
        ds = c3d_reader.read_c3d_trial(path)
    assert list(ds.marker.values) == ["RFOO", "LHEE", "RFOO_2"]
    assert ds.indexes["marker"].is_unique
    np.testing.assert_allclose(ds.marker_position.sel(marker="RFOO_2").values * 1000, pts[:, 2])
    assert "RFOO -> RFOO_2" in ds.attrs["c3d_notes"]


def test_missing_point_units_are_said_to_be_assumed(tmp_path):
    from cgstore.formats.readers import c3d as c3d_reader
    from gaze_format_helpers import write_mips_c3d

    pts = np.arange(2 * 2 * 3, dtype=float).reshape(2, 2, 3) * 100
    path = tmp_path / "nounits.c3d"
    write_mips_c3d(path, pts, ["A", "B"], 50.0, units=None)
    with pytest.warns(UserWarning, match="no POINT:UNITS parameter: positions are assumed in mm"):
        ds = c3d_reader.read_c3d_trial(path)
    np.testing.assert_allclose(ds.marker_position.values, pts / 1000, rtol=1e-6)
    assert "assumed in mm" in ds.attrs["c3d_notes"]

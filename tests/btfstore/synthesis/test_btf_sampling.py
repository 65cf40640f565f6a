"""The generated Dome I sampling against the real Bonn table, and the table loader's errors."""

from pathlib import Path

import numpy as np
import pytest
from cgstore.btfstore import sampling
from cgstore.formats.errors import FormatError

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "btf"
TABLE = DATA / "bonn_dome1_angles.bin"


def test_generated_dome1_matches_real_table():
    real = sampling.load_bonn_angles(TABLE)
    gen = sampling.dome1()
    assert len(real) == len(gen) == 151
    # the table is float32-rounded radians: agreement to 1e-6 rad, direction by direction
    assert np.max(sampling.angular_distance(real, gen)) < 1e-5
    np.testing.assert_allclose(gen.theta, real.theta, atol=1e-6)
    dphi = np.angle(np.exp(1j * (gen.phi - real.phi)))
    assert np.max(np.abs(dphi[gen.theta > 0])) < 1e-5


def test_real_table_raw_layout():
    raw = np.fromfile(TABLE, "<f8").reshape(3, 151)  # phi row, elevation row, index row
    assert np.array_equal(raw[2], np.arange(1, 152))
    # elevation of the first direction (zenith) is 90 deg
    assert raw[1, 0] == pytest.approx(np.pi / 2, abs=1e-6)


def test_ring_structure_and_ubo2003():
    s = sampling.dome1()
    counts = np.unique(np.round(np.degrees(s.theta), 3), return_counts=True)[1]
    assert counts.tolist() == [1, 6, 12, 12, 12, 18, 18, 24, 24, 24]
    assert np.all((s.phi >= -np.pi) & (s.phi < np.pi))
    u = sampling.ubo2003()
    assert len(u) == 81
    np.testing.assert_allclose(np.linalg.norm(u.vectors(), axis=1), 1.0)
    assert sampling.nearest_directions(s, s.theta[[5, 77]], s.phi[[5, 77]]).tolist() == [5, 77]


@pytest.mark.parametrize(
    "values, message",
    [
        (np.zeros(7), "expected 3 x n float64"),
        (np.array([0.0, 0.0, 1.0, 1.0, 2.0, 2.0]), "1-based indices"),
        (np.array([0.0, np.nan, 1.0]), "NaN or Inf"),
        (np.array([0.0, -0.5, 1.0]), "elevations must lie"),
    ],
)
def test_bad_tables(tmp_path, values, message):
    path = tmp_path / "bad.bin"
    values.astype("<f8").tofile(path)
    with pytest.raises(FormatError, match=message):
        sampling.load_bonn_angles(path)

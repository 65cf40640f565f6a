"""Export of a trial for OpenSim (TRC markers, MOT forces) and as one CSV per stream.

The written files are read back with pandas, independently of the writer.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from cgstore.formats import registry
from cgstore.formats.errors import FormatError
from cgstore.formats.readers.c3d import read_c3d
from cgstore.tools.cli import main
from gaze_format_helpers import DATA

PIG = DATA / "mocap" / "PiG_Motion-FlatFoot-Full.c3d"


@pytest.fixture(scope="module")
def pig():
    return read_c3d(PIG)


def test_trc_markers_in_mm_read_back_with_pandas(tmp_path, pig):
    out = tmp_path / "pig.trc"
    assert main(["convert", str(PIG), str(out)]) == 0
    ds = next(iter(pig.values()))
    lines = out.read_text().splitlines()
    assert lines[0].startswith("PathFileType\t4\t(X/Y/Z)")
    meta = dict(zip(lines[1].split("\t"), lines[2].split("\t"), strict=True))
    assert meta["NumFrames"] == "315" and meta["Units"] == "mm" and float(meta["DataRate"]) == 100
    assert meta["OrigDataStartFrame"] == str(ds.time_mocap.attrs["first_frame"])
    names = [n for n in lines[3].split("\t")[2:] if n]
    assert names == [str(m) for m in ds.marker.values]
    table = pd.read_csv(out, sep="\t", skiprows=6, header=None)
    assert table.shape == (315, 2 + 3 * len(names))
    np.testing.assert_allclose(table[1].to_numpy(), ds.time_mocap.values, atol=1e-6)
    pos = table.iloc[:, 2:].to_numpy().reshape(315, len(names), 3)
    np.testing.assert_allclose(
        pos, ds.marker_position.values * 1000.0, rtol=1e-6, atol=1e-3, equal_nan=True
    )
    assert np.isnan(pos).any()  # missing samples are empty fields


def test_mot_forces_read_back_with_pandas(tmp_path, pig):
    out = tmp_path / "pig.mot"
    registry.write(out, pig)
    ds = next(iter(pig.values()))
    table = pd.read_csv(out, sep="\t", skiprows=6)
    assert table.shape == (3150, 19)
    assert out.read_text().splitlines()[2] == "nRows=3150"
    loaded = np.isfinite(ds.platform_cop.values[:, 0, 0])
    for a, axis in enumerate("xyz"):
        np.testing.assert_allclose(
            table[f"1_ground_force_v{axis}"].to_numpy()[loaded],
            ds.platform_force.values[loaded, 0, a],
            atol=1e-6,
        )
        np.testing.assert_allclose(
            table[f"1_ground_force_p{axis}"].to_numpy()[loaded],
            ds.platform_cop.values[loaded, 0, a],
            atol=1e-6,
        )
    assert (table["1_ground_force_vz"].to_numpy()[~loaded] == 0).all()


def test_one_csv_per_stream(tmp_path, pig):
    out = tmp_path / "pig.streams.csv"
    registry.write(out, pig, "stream_csv")
    ds = next(iter(pig.values()))
    mocap = pd.read_csv(tmp_path / "pig.mocap.csv")
    analog = pd.read_csv(tmp_path / "pig.analog.csv")
    np.testing.assert_allclose(mocap["time_s"].to_numpy(), ds.time_mocap.values)
    np.testing.assert_allclose(
        mocap["LBHD_z"].to_numpy(), ds.marker_position.sel(marker="LBHD").values[:, 2], rtol=1e-6
    )
    assert len(analog) == ds.sizes["time_analog"]
    np.testing.assert_allclose(analog["time_s"].to_numpy(), ds.time_analog.values)
    with pytest.raises(FormatError, match="no markers to write as TRC"):
        registry.write(tmp_path / "k.trc", read_c3d(DATA / "mocap" / "Kistler.c3d"))

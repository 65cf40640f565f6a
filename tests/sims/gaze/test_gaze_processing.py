"""Recorded processing steps (gap filling, zero-phase low-pass), % gait cycle, safe resampling."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cgstore.formats.errors import NumericalError
from cgstore.formats.schemas import gaze
from cgstore.sims.gaze import processing, signals
from cgstore.tools.cli import main
from gaze_sim_helpers import PIG
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt

RATE = 100.0


def _trial(values):
    t = np.arange(values.size) / RATE
    ds = gaze.from_numpy({"mocap": t}, {"head_pitch": values}, trial="x")
    ds["time_mocap"].attrs["rate_hz"] = RATE
    return ds, t


def test_fill_gaps_up_to_the_limit_and_records_the_step():
    t = np.arange(300) / RATE
    y = np.sin(2 * np.pi * 0.7 * t)
    gappy = y.copy()
    gappy[50:55] = np.nan  # 0.06 s between valid neighbours: filled
    gappy[150:200] = np.nan  # 0.51 s: left alone
    ds, _ = _trial(gappy)
    out = processing.fill_gaps(ds, "head_pitch", max_gap_s=0.1)
    ok = np.isfinite(gappy)
    expected = CubicSpline(t[ok], gappy[ok])(t[50:55])
    np.testing.assert_allclose(out.head_pitch.values[50:55], expected, rtol=1e-5)
    np.testing.assert_allclose(out.head_pitch.values[50:55], y[50:55], atol=5e-5)  # float32
    assert np.isnan(out.head_pitch.values[150:200]).all()
    step = json.loads(out.head_pitch.attrs["processing_history"])[-1]
    assert step == {"step": "fill_gaps", "method": "spline", "max_gap_s": 0.1, "filled": 5}
    assert json.loads(out.attrs["processing_history"])[-1]["variable"] == "head_pitch"
    assert np.isnan(ds.head_pitch.values[50])  # input unchanged


def test_lowpass_is_zero_phase_and_never_filters_across_gaps():
    rng = np.random.default_rng(0)
    t = np.arange(400) / RATE
    y = np.sin(2 * np.pi * 1.0 * t) + rng.normal(0, 0.2, t.size)
    y[200:210] = np.nan
    ds, _ = _trial(y)
    out = processing.lowpass(ds, "head_pitch", cutoff_hz=6.0)
    b, a = butter(4, 6.0 / 50.0)
    np.testing.assert_allclose(out.head_pitch.values[:200], filtfilt(b, a, y[:200]), rtol=1e-5)
    np.testing.assert_allclose(out.head_pitch.values[210:], filtfilt(b, a, y[210:]), rtol=1e-5)
    assert np.isnan(out.head_pitch.values[200:210]).all()
    # zero phase: a clean 1 Hz sine (in the pass band) comes out unshifted
    clean = np.sin(2 * np.pi * 1.0 * t)
    passed = processing.lowpass(_trial(clean)[0], "head_pitch", cutoff_hz=6.0)
    np.testing.assert_allclose(passed.head_pitch.values[50:350], clean[50:350], atol=2e-3)
    hist = json.loads(
        processing.fill_gaps(out, "head_pitch", max_gap_s=0.2).attrs["processing_history"]
    )
    assert [h["step"] for h in hist] == ["lowpass", "fill_gaps"]
    with pytest.raises(NumericalError, match="Nyquist frequency 50 Hz"):
        processing.lowpass(ds, "head_pitch", cutoff_hz=60.0)


def test_normalise_cycles_mean_and_spread():
    t = np.arange(0, 3.0, 0.01)
    starts, ends = np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0, 2.99])
    amp = np.repeat([1.0, 2.0, 3.0], 100)
    v = amp * np.sin(np.pi * (t % 1.0))
    res = processing.normalise_cycles(t, v, starts, ends, points=11)
    np.testing.assert_allclose(res["percent"], np.arange(0, 101, 10))
    np.testing.assert_allclose(res["mean"][5], 2.0, atol=0.02)
    np.testing.assert_allclose(res["std"][5], np.std([1.0, 2.0, 3.0]), atol=0.02)
    assert res["n"].tolist() == [3] * 11


def test_resampling_does_not_bridge_long_gaps_by_default():
    t_from = np.arange(0, 2.0, 0.01)
    v = np.cos(t_from)
    v[50:100] = np.nan  # 0.5 s of track loss
    t_to = np.arange(0, 2.0, 0.005)
    safe, attrs = signals.resample(v, t_from, t_to)
    assert np.isnan(safe[(t_to > 0.5) & (t_to < 0.99)]).all()
    assert attrs["max_gap_s"] == pytest.approx(0.03)
    v[20] = np.nan  # one lost sample is still bridged
    short, _ = signals.resample(v, t_from, t_to)
    assert np.isfinite(short[40])
    bridged, attrs = signals.resample(v, t_from, t_to, max_gap_s=None)
    assert np.isfinite(bridged).sum() > np.isfinite(safe).sum() and attrs["max_gap_s"] == -1.0


def test_normalise_from_the_cli(tmp_path, capsys):
    store = tmp_path / "pig.h5"
    assert main(["convert", str(PIG), str(store)]) == 0
    capsys.readouterr()
    assert main(["gaze", "normalise", str(store), "PiG_Motion-FlatFoot-Full", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["units"] == "deg" and out["cycles"] == "events" and out["n_cycles"] == 6
    assert len(out["mean"]) == 101 and out["n"][50] == 6
    assert -20 < out["mean"][50] < 0 and 0 < out["std"][50] < 5
    assert main(["gaze", "normalise", str(store), "PiG_Motion-FlatFoot-Full"]) == 0
    text = capsys.readouterr().out
    assert "head over 6 step cycles (events), deg" in text and "100.0" in text

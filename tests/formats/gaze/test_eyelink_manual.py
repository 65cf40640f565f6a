"""EyeLink ASC as the EyeLink manual defines it: START/END blocks, declared layout, offsets.

Calibration reports continue on lines of numbers; before this reader kept to
the manual's blocks they became fake samples (a 35-minute clock shift) or
stopped the reader. The two real exports in ../shared/data are read and
checked against their own text, parsed here line by line.
"""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.formats import registry
from cgstore.formats.errors import FormatError
from cgstore.formats.readers import eyelink_asc
from gaze_format_helpers import DATA

EYE = DATA / "eye"

ASC = """** CONVERTED FROM D:\\\\rec.edf using edfapi 4.2
MSG\t1000 !CAL
>>>>>>> CALIBRATION (HV9,P-CR) FOR LEFT: <<<<<<<<<
MSG\t1000 !CAL Cal coeff:(X=a+bx+cy+dxx+eyy,Y=f+gx+goaly+ixx+jyy)
   227.35 -1.5024  153.47 -0.1679 -0.22845
227.35 -1.5024  153.47 -0.1679 -0.22845
9.5364e-06,  3.4194e-05
MSG\t2999 DISPLAY_COORDS 0 0 1023 767
START\t3000 \tLEFT\tSAMPLES\tEVENTS
SAMPLES\tGAZE\tLEFT\tRATE\t 500.00\tTRACKING\tCR\tFILTER\t2
3000\t  512.0\t  384.0\t 1000.0\t...
3002\t  513.0\t  385.0\t 1001.0\t...
3004\t   .\t   .\t    0.0\t...
MSG\t3004 -4 SYNCTIME
MSG\t3005 TRIALID 7 3
EFIX L   3000\t3002\t4\t  512.5\t  384.5\t   1000
EBLINK L 3004\t3004\t2
END\t3004 \tSAMPLES\tEVENTS\tRES\t 38.0\t 35.0
MSG\t3500 !CAL VALIDATION HV9 L LEFT  GOOD
  0.11 deg.
START\t4000 \tLEFT\tSAMPLES\tEVENTS
SAMPLES\tGAZE\tLEFT\tVEL\tRES\tRATE\t 500.00\tTRACKING\tCR\tFILTER\t2\tINPUT
4000\t  600.0\t  300.0\t 1100.0\t  12.5\t -3.0\t  38.1\t  35.2\t  127.0\t...
4002\t  601.0\t  301.0\t 1101.0\t  13.5\t -4.0\t  38.2\t  35.3\t  0.0\t...
END\t4002 \tSAMPLES\tEVENTS\tRES\t 38.0\t 35.0
"""


@pytest.fixture
def asc(tmp_path):
    p = tmp_path / "rec.asc"
    p.write_text(ASC)
    return p


def test_samples_only_inside_blocks_with_the_declared_columns(asc):
    ds = eyelink_asc.read_eyelink(asc)
    # 3 + 2 samples; the calibration numbers (indented or not) are not samples
    np.testing.assert_allclose(ds.time_eye.values, [0, 0.002, 0.004, 1.0, 1.002])
    assert (
        ds.time_eye.attrs["time_origin"] == 3000 and ds.time_eye.attrs["time_origin_units"] == "ms"
    )
    assert ds.time_eye.attrs["n_gaps"] == 1 and ds.time_eye.attrs["max_gap_s"] == pytest.approx(
        0.996
    )
    np.testing.assert_allclose(ds.gaze_x.values, [512, 513, np.nan, 600, 601])
    # columns declared by the second block only: NaN in the first
    np.testing.assert_allclose(ds.gaze_vx.values, [np.nan] * 3 + [12.5, 13.5])
    np.testing.assert_allclose(ds.resolution_y.values, [np.nan] * 3 + [35.2, 35.3])
    np.testing.assert_allclose(ds.input.values, [np.nan] * 3 + [127.0, 0.0])
    assert ds.attrs["recording_blocks"] == 2


def test_events_inclusive_durations_and_message_offsets(asc):
    ds = eyelink_asc.read_eyelink(asc)
    ev: dict[str, tuple[float, float]] = {}
    for lab, t, d in zip(
        ds.event_label.values, ds.event_time.values, ds.event_duration.values, strict=True
    ):
        ev.setdefault(str(lab), (float(t), float(d)))  # the first of each label
    assert ev["fixation"] == pytest.approx((0.0, 0.004))  # 3000..3002 at 500 Hz: 4 ms
    assert ev["blink"] == pytest.approx((0.004, 0.002))  # one sample: one period
    assert ev["SYNCTIME"][0] == pytest.approx(0.008)  # MSG 3004 -4: time - offset = 3008
    assert ev["TRIALID 7 3"][0] == pytest.approx(0.005)  # no offset: text kept whole
    assert ev["recording start"][0] == 0.0 and ev["recording end"][0] == pytest.approx(0.004)
    assert ev["!CAL"][0] == pytest.approx(-2.0)  # before the first sample, kept


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ("3002\t  513.0", "line 12: bad sample time '9.5364e-06,'"),
        ("4002\t  601.0\t  301.0\t 1101.0\t  13.5", "line 24: sample has 4 fields, expected 8"),
        ("4000\t  600.0", "line 23: column gaze_x: expected a number or '.', found 'x'"),
    ],
)
def test_bad_lines_inside_a_block_name_the_line(tmp_path, bad, message):
    text = ASC
    if bad.startswith("3002"):
        text = text.replace("3002\t  513.0\t  385.0\t 1001.0\t...", "9.5364e-06,  3.4194e-05")
    elif bad.startswith("4002"):
        text = text.replace(
            "4002\t  601.0\t  301.0\t 1101.0\t  13.5\t -4.0\t  38.2\t  35.3\t  0.0\t...",
            "4002\t  601.0\t  301.0\t 1101.0\t  13.5",
        )
    else:
        text = text.replace("4000\t  600.0", "4000\t  x")
    p = tmp_path / "bad.asc"
    p.write_text(text)
    with pytest.raises(FormatError, match=message):
        eyelink_asc.read_eyelink(p)


def test_no_block_no_samples(tmp_path):
    p = tmp_path / "cal_only.asc"
    p.write_text(ASC.split("START")[0])
    with pytest.raises(FormatError, match=r"no samples found inside START \.\.\. END blocks"):
        eyelink_asc.read_eyelink(p)


def _block_samples(path):
    """The file's sample lines, by the manual: column-0 digits between START and END."""
    rows, inside = [], False
    for line in path.read_text().splitlines():
        if line.startswith("START"):
            inside = True
        elif line.startswith("END"):
            inside = False
        elif inside and line[:1].isdigit():
            rows.append(line.split())
    return rows


@pytest.mark.parametrize(
    ("name", "eyes", "rate", "n"),
    [
        ("eyelink_binocular_example.asc", "left,right", 1000.0, 368),
        ("eyelink_monocular_2khz_example.asc", "left", 2000.0, 16),
    ],
)
def test_real_exports_read(name, eyes, rate, n):
    path = EYE / name
    assert registry.detect(path).name == "eyelink_asc"
    ds = eyelink_asc.read_eyelink(path)
    rows = _block_samples(path)
    assert ds.sizes["time_eye"] == len(rows) == n
    assert ds.attrs["recorded_eyes"] == eyes and ds.time_eye.attrs["rate_hz"] == rate
    stamps = np.array([float(r[0]) for r in rows])
    np.testing.assert_allclose(ds.time_eye.values, (stamps - stamps[0]) / 1000)
    x = "gaze_x" if eyes == "left" else "gaze_x_left"
    expected = np.array([np.nan if r[1] == "." else float(r[1]) for r in rows])
    np.testing.assert_allclose(ds[x].values, expected, equal_nan=True)
    fix = ds.event_label.values == "fixation"
    assert fix.any()
    text = path.read_text().splitlines()
    first = next(line.split() for line in text if line.startswith("EFIX"))
    assert ds.event_duration.values[fix][0] == pytest.approx(float(first[4]) / 1000)
    assert float(first[4]) == pytest.approx(float(first[3]) - float(first[2]) + 1000 / rate)


def test_monocular_2khz_keeps_its_input_column():
    ds = eyelink_asc.read_eyelink(EYE / "eyelink_monocular_2khz_example.asc")
    assert "input" in ds and np.all(ds.input.values == 0.0)
    assert ds.time_eye.attrs["time_origin"] == 2154556.5
    # MSG 2154599.0 -11 !V DRAW_LIST ...: time - offset
    labels = list(ds.event_label.values)
    k = next(i for i, lab in enumerate(labels) if lab.startswith("!V DRAW_LIST"))
    assert ds.event_time.values[k] == pytest.approx((2154599.0 + 11 - 2154556.5) / 1000)


def test_eye_option_must_name_a_recorded_eye(asc):
    with pytest.raises(
        FormatError, match=r"option eye='right': expected one of the recorded eyes \(left\)"
    ):
        eyelink_asc.read_eyelink(asc, eye="right")
    assert eyelink_asc.read_eyelink(asc, eye="left").sizes["time_eye"] == 5

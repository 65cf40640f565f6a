"""Colour models: exact Bonn definitions, round trips across 8 decades, configs, errors."""

from __future__ import annotations

import json

import dask.array as da
import numpy as np
import pytest
from cgstore.formats.color_models import (
    BONN_EPS,
    COLOR_MODELS,
    ColorModel,
    bonn_color_model,
    color_model_from_config,
    get_color_model,
)
from cgstore.formats.errors import FormatError, SchemaError
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

ROTATION = np.array(
    [[0.58, 0.58, 0.57], [0.71, 0.0, -0.70], [-0.41, 0.82, -0.40]], dtype=np.float64
)
MEAN = (0.2, 0.25, 0.1)


def make(name: str) -> ColorModel:
    if name == "pca":
        return get_color_model("pca", mean=MEAN, matrix=ROTATION.tolist())
    return get_color_model(name)


# Tolerances of decode(encode(x)) relative to the largest |value| of each pixel
# (plus |mean| for PCA, whose coded values carry the mean's magnitude).
RTOL = {np.float64: 1e-12, np.float32: 2e-6}


def _tolerance(name: str, x: np.ndarray, dtype: type) -> np.ndarray:
    scale = np.abs(x).max(axis=-1, keepdims=True)
    if name == "pca":
        scale = scale + max(abs(v) for v in MEAN)
    rtol = RTOL[dtype] * (16 if name == "pca" and dtype is np.float32 else 1)
    atol = 2.1 * BONN_EPS if name == "ylog_ulog_vlog" else 0.0  # |chroma| < eps -> ±eps
    return rtol * scale + atol


pixels = hnp.arrays(
    np.float64,
    st.tuples(st.integers(1, 20), st.just(3)),
    elements=st.floats(-4.0, 4.0),  # log10 of the channel values: 8 decades
)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("name", sorted(COLOR_MODELS))
@settings(max_examples=60, deadline=None)
@given(log10=pixels, spread=st.floats(-1.0, 1.0))
def test_round_trip_across_eight_decades(name, dtype, log10, spread):
    # one luminance level per pixel in 1e-4 .. 1e4, channel ratios within 10**±1
    base = log10[:, :1]
    x = (10.0 ** (base + spread * np.tanh(log10 - base))).astype(dtype)
    model = make(name)
    back = model.decode(model.encode(x))
    assert back.dtype == dtype
    err = np.abs(back.astype(np.float64) - x.astype(np.float64))
    assert np.all(err <= _tolerance(name, x.astype(np.float64), dtype))


@pytest.mark.parametrize("name", sorted(COLOR_MODELS))
def test_config_is_json_and_rebuilds_the_model(name):
    model = make(name)
    config = json.loads(json.dumps(model.config()))
    assert config["name"] == name
    assert color_model_from_config(config) == model
    assert color_model_from_config(model.to_json()) == model
    assert model.color_space in ("linear_rgb", "yuv", "yuv_log", "ycocg")


def test_bonn_decoders_are_bonns_formulas():
    # Independent reference: btflib's undecorrelate, written out per model.
    rng = np.random.default_rng(1)
    coded = rng.uniform(-1, 1, (50, 3))
    m_yuv = np.array([[1, 0, 1.13983], [1, -0.39465, -0.5806], [1, 2.03211, 0]])
    m_ycocg = np.array([[1, 1, -1], [1, 0, 1], [1, -1, -1]])
    eps = 1e-5
    ref = {0: coded, 1: coded @ m_yuv.T, 4: coded @ m_ycocg.T}
    v = coded.copy()
    v[:, 0] = np.exp(v[:, 0]) - eps
    ref[9] = v @ m_yuv.T
    v = coded.copy()
    v[:, 0] = np.exp(v[:, 0]) - eps
    v[:, 1:] = np.sign(v[:, 1:]) * np.exp(np.abs(v[:, 1:]) + np.log(eps))
    ref[10] = v @ m_yuv.T
    v = coded.copy()
    v[:, 0] = np.exp(v[:, 0]) - eps
    v[:, 1:] = v[:, 1:] * (v[:, :1] + eps)
    ref[11] = v @ m_yuv.T
    ref[12] = np.exp(coded) - eps
    ref[3] = coded @ ROTATION + np.array(MEAN)
    params = {"mean": MEAN, "matrix": ROTATION}
    names = {0: "rgb", 1: "yuv", 3: "pca", 4: "ycocg", 9: "ylog_uv"}
    names |= {10: "ylog_ulog_vlog", 11: "yuv_log", 12: "rgb_log"}
    for code, expected in ref.items():
        model = bonn_color_model(code, params)
        assert model.name == names[code]
        assert model.bonn_code == code
        np.testing.assert_allclose(model.decode(coded), expected, rtol=1e-13, atol=1e-15)


def test_paper_transform_values():
    # log Y, U/Y, V/Y with Y from the exact inverse of Bonn's YUV->RGB matrix
    model = get_color_model("yuv_log")
    grey = np.array([2.0, 2.0, 2.0])
    y, u_over_y, v_over_y = model.encode(grey)
    assert y == pytest.approx(np.log(2.0 + 1e-5), rel=1e-12)
    assert abs(u_over_y) < 1e-12 and abs(v_over_y) < 1e-12
    ycocg = get_color_model("ycocg").encode(np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(ycocg, [2.0, -1.0, 0.0], atol=1e-15)


def test_hdr_values_far_above_one_are_not_clamped():
    x = np.array([[1e4, 3e3, 50.0]], dtype=np.float32)
    for name in COLOR_MODELS:
        back = make(name).decode(make(name).encode(x))
        assert back.max() > 9999.0
        np.testing.assert_allclose(back, x, rtol=0, atol=16 * 2e-6 * 1e4)


@pytest.mark.parametrize("name", ["yuv_log", "ylog_uv", "ylog_ulog_vlog", "rgb_log"])
def test_log_models_are_safe_at_zero_and_negative_luminance(name):
    model = make(name)
    x = np.array([[0.0, 0.0, 0.0], [-1.0, -2.0, -0.5], [-1e-7, 0.0, 1e-7]])
    coded = model.encode(x)
    assert np.all(np.isfinite(coded))
    back = model.decode(coded)
    assert np.all(np.isfinite(back))
    np.testing.assert_allclose(back[0], 0.0, atol=3e-5)  # zero decodes to zero (within eps)
    if name == "rgb_log":
        np.testing.assert_allclose(back[1], 0.0, atol=1e-12)  # negative part dropped


def test_yuv_log_keeps_chroma_exactly_when_luminance_is_negative():
    model = get_color_model("yuv_log")
    yuv = np.array([-0.5, 0.1, -0.2])  # Y < 0: only Y is lost
    rgb = yuv @ np.array([[1, 0, 1.13983], [1, -0.39465, -0.5806], [1, 2.03211, 0]]).T
    back = model.decode(model.encode(rgb))
    expected = (
        np.array([0.0, 0.1, -0.2])
        @ np.array([[1, 0, 1.13983], [1, -0.39465, -0.5806], [1, 2.03211, 0]]).T
    )
    np.testing.assert_allclose(back, expected, atol=2e-5)


def test_channel_axis_and_dask_arrays():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 5, (4, 3, 6, 5)).astype(np.float32)
    model = get_color_model("yuv_log")
    per_pixel = np.moveaxis(model.encode(np.moveaxis(x, 1, -1)), -1, 1)
    np.testing.assert_array_equal(model.encode(x, axis=1), per_pixel)
    lazy = da.from_array(x, chunks=(2, 1, 3, 5))
    coded = model.encode(lazy, axis=1)
    assert isinstance(coded, da.Array) and coded.dtype == np.float32
    np.testing.assert_allclose(coded.compute(), per_pixel, rtol=1e-6)
    np.testing.assert_allclose(model.decode(coded, axis=1).compute(), x, rtol=1e-5)


def test_multispectral_channels_with_per_channel_models():
    x = np.linspace(0.1, 9.0, 40).reshape(5, 8)
    for name in ("rgb", "rgb_log"):
        np.testing.assert_allclose(make(name).decode(make(name).encode(x)), x, rtol=1e-12)


def test_errors():
    with pytest.raises(FormatError, match="unknown colour model 'lab'; known models: rgb"):
        get_color_model("lab")
    with pytest.raises(FormatError, match="unsupported Bonn colour model 2; supported: 0 .rgb."):
        bonn_color_model(2)
    with pytest.raises(FormatError, match="eps must be a positive finite number, got -1.0"):
        get_color_model("yuv_log", eps=-1)
    with pytest.raises(FormatError, match="bad parameters"):
        get_color_model("yuv", eps=1e-3)
    with pytest.raises(FormatError, match="the matrix is singular"):
        get_color_model("pca", matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 0]])
    with pytest.raises(FormatError, match=r"expected mean \(3,\) and matrix \(3, 3\)"):
        get_color_model("pca", mean=[0, 0])
    with pytest.raises(
        SchemaError,
        match="'yuv': expected 3 channels along the channel axis, found 4",
    ):
        get_color_model("yuv").encode(np.zeros((2, 4)))
    with pytest.raises(FormatError, match="needs a 'name'"):
        color_model_from_config({"eps": 1})
    with pytest.raises(FormatError, match="not JSON"):
        color_model_from_config("{nope")

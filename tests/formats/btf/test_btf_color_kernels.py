"""The numba fast path of ``yuv_log`` equals the numpy reference formulas, in any layout."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.formats.color_models import get_color_model


def _reference(model, x: np.ndarray, axis: int, func: str) -> np.ndarray:
    """The numpy implementation (``_encode``/``_decode`` on a channel-last float64 copy)."""
    work = np.moveaxis(x.astype(np.float64), axis, -1)
    out = getattr(model, func)(work)
    return np.moveaxis(out, -1, axis).astype(x.dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("axis", [0, 2, -1])
def test_yuv_log_kernel_matches_numpy(dtype, axis):
    rng = np.random.default_rng(1)
    shape = [4, 5, 6, 7]
    shape[axis] = 3
    # HDR over 8 decades, zeros and negative noise (Y <= 0 is guarded by eps)
    x = (10.0 ** rng.uniform(-6, 2, shape) * rng.choice([1, 1, 1, 0, -1e-3], shape)).astype(dtype)
    model = get_color_model("yuv_log")
    coded = model.encode(x, axis=axis)
    assert coded.dtype == dtype and coded.shape == x.shape
    rtol = 1e-6 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(coded, _reference(model, x, axis, "_encode"), rtol=rtol, atol=0)
    back = model.decode(coded, axis=axis)
    np.testing.assert_allclose(
        back, _reference(model, coded, axis, "_decode"), rtol=rtol, atol=1e-12
    )


def test_yuv_log_kernel_on_strided_input_and_eps():
    x = np.random.default_rng(2).random((3, 8, 9))[:, ::2, ::3]  # not contiguous
    model = get_color_model("yuv_log", eps=1e-3)
    np.testing.assert_allclose(
        model.encode(x, axis=0), _reference(model, x, 0, "_encode"), rtol=1e-12
    )

"""Odd region sizes (17, 19, 23 texels on either axis) through every stage with 24 components."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.enlarge.constrained_qp import alternate_synthesis_and_qp
from cgstore.btfstore.enlarge.statistical_synthesis import statistical_synthesis
from cgstore.btfstore.enlarge.texture_optimisation import texture_optimisation


@pytest.mark.parametrize(
    ("sample", "target"),
    [((17, 19), (23, 17)), ((19, 23), (17, 19)), ((23, 17), (19, 23))],
)
def test_odd_sizes_run_through_texture_optimisation_synthesis_and_qp(sample, target):
    rng = np.random.default_rng(sum(sample) + sum(target))
    k = 6  # more than 4 channels at non-integer scale ratios (the cv2 INTER_AREA crash)
    Z = rng.standard_normal((k, *sample))
    C_S = rng.standard_normal((3, *sample))
    C = rng.standard_normal((3, *target))
    tex = texture_optimisation(Z, C_S, C, max_iter=2, n_components=8)
    assert tex.Z.shape == (k, *target) and np.isfinite(tex.Z).all()
    assert [lv.target_shape for lv in tex.levels][-1] == target
    A = np.linalg.qr(rng.standard_normal((k, 3)))[0].T  # 3 orthonormal constraint rows

    def synthesise(R):
        return statistical_synthesis(R, Z, iterations=1)

    alt = alternate_synthesis_and_qp(tex.Z, A, C, synthesise, max_iter=2)
    assert alt.Z.shape == (k, *target) and np.isfinite(alt.Z_last_synthesis).all()
    assert np.max(np.abs(A @ alt.Z.reshape(k, -1) - C.reshape(3, -1))) < 1e-9


@pytest.mark.parametrize("shape", [(17, 19), (23, 17), (19, 23)])
@pytest.mark.parametrize("statistics", ["full", "subset"])
def test_odd_sized_exemplar_is_a_fixed_point_of_statistical_synthesis(shape, statistics):
    """pyrtools reconstructs odd sizes only roughly: the synthesis pads them to even."""
    import warnings

    ex = np.random.default_rng(shape[0]).standard_normal((1, *shape))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # pyrtools warns on odd sizes: none may reach it
        out = statistical_synthesis(ex, ex, iterations=1, statistics=statistics)
    assert out.shape == ex.shape
    np.testing.assert_allclose(out, ex, atol=1e-3 * np.abs(ex).max())

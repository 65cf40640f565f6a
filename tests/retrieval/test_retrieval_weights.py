"""Algorithm 1 (matrix of weights) and saliency-map normalisation."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.formats.errors import NumericalError
from cgstore.retrieval.saliency import saliency_model
from cgstore.retrieval.weights import (
    apply_threshold,
    matrix_of_weights,
    normalise_map,
)


def test_medians_per_cell_and_threshold():
    rng = np.random.default_rng(0)
    sal = rng.random((12, 9))
    w = matrix_of_weights(sal, 3, 0.0)
    norm = (sal - sal.min()) / (sal.max() - sal.min())
    for i in range(3):
        for j in range(3):
            assert w[i, j] == pytest.approx(np.median(norm[4 * i : 4 * i + 4, 3 * j : 3 * j + 3]))
    wt = matrix_of_weights(sal, 3, 0.5)
    assert np.array_equal(wt, np.where(w < 0.5, 0.0, w))
    assert np.array_equal(apply_threshold(w, 0.5), wt)


def test_region_and_uneven_grid():
    sal = np.zeros((20, 20))
    sal[2:18, 2:18] = np.arange(16)[:, None] * np.ones(16)
    w = matrix_of_weights(sal, 4, 0.0, region=(2, 18, 2, 18))
    expected = np.array([1.5, 5.5, 9.5, 13.5]) / 15.0
    np.testing.assert_allclose(w, np.repeat(expected[:, None], 4, 1))
    assert matrix_of_weights(sal, 7).shape == (7, 7)


def test_grid_larger_than_map():
    w = matrix_of_weights(np.array([[0.0, 1.0], [1.0, 0.0]]), 4)
    assert w.shape == (4, 4)
    assert set(np.unique(w)) <= {0.0, 1.0}


def test_flat_map_normalises_to_ones_and_nan_is_refused():
    assert np.array_equal(normalise_map(np.full((3, 3), 2.5)), np.ones((3, 3)))
    with pytest.raises(NumericalError, match="NaN or Inf"):
        normalise_map(np.array([[0.0, np.nan]]))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"grid": 0}, "grid must be >= 1"), ({"grid": 2, "threshold": 1.5}, "threshold must be")],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        matrix_of_weights(np.ones((4, 4)), **kwargs)


def test_unknown_model():
    with pytest.raises(ValueError, match="unknown saliency model 'itti'"):
        saliency_model("itti")

"""Eq. 1 and Eq. 2 as printed, their plain distances, 0/0 in Canberra, ranking direction."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.retrieval.similarity import (
    histogram_intersection,
    weighted_canberra,
    weighted_canberra_similarity,
    weighted_euclidean_similarity,
    weighted_sq_euclidean,
)
from scipy.spatial import distance

rng = np.random.default_rng(0)


def test_canberra_zero_over_zero_is_zero():
    q = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    x = np.array([[[0.0, 2.0, 1.0], [0.0, 0.0, 0.0]]])
    assert weighted_canberra(q, x).tolist() == [1.0]
    # Eq. 2: every 0/0 term counts as a perfect match (1 - 0)
    assert weighted_canberra_similarity(q, x).tolist() == [5.0]
    assert weighted_canberra(q, q[None]).tolist() == [0.0]
    assert np.isfinite(weighted_canberra(np.zeros((2, 3)), np.zeros((4, 2, 3)))).all()


def test_canberra_matches_scipy_per_cell():
    q = rng.normal(size=(5, 31))
    q[0, :4] = 0
    x = rng.normal(size=(3, 5, 31))
    x[1, 0, :4] = 0
    w = rng.random(5)
    ref = [sum(w[c] * distance.canberra(q[c], x[n, c]) for c in range(5)) for n in range(3)]
    np.testing.assert_allclose(weighted_canberra(q, x, w), ref, rtol=1e-12)


def test_eq2_literal():
    q, x, w = rng.normal(size=(4, 6)), rng.normal(size=(2, 4, 6)), rng.random(4)
    lit = [
        sum(
            (
                sum(
                    1 - abs(q[c, i] - x[n, c, i]) / (abs(q[c, i]) + abs(x[n, c, i]))
                    for i in range(6)
                )
            )
            * w[c]
            for c in range(4)
        )
        for n in range(2)
    ]
    np.testing.assert_allclose(weighted_canberra_similarity(q, x, w), lit, rtol=1e-12)


def test_eq1_literal_and_relation_to_the_distance():
    q = rng.random((4, 3, 2)) * 0.3
    x = rng.random((5, 4, 3, 2)) * 0.3
    w = rng.random(4)
    lit = [
        np.sqrt(sum(((1 - (q[c] - x[n, c]) ** 2) * w[c]).sum() for c in range(4))) for n in range(5)
    ]
    np.testing.assert_allclose(weighted_euclidean_similarity(q, x, w), lit, rtol=1e-12)
    ref = [
        sum(distance.sqeuclidean(q[c].ravel(), x[n, c].ravel(), np.full(6, w[c])) for c in range(4))
        for n in range(5)
    ]
    np.testing.assert_allclose(weighted_sq_euclidean(q, x, w), ref, rtol=1e-12)


def test_ranking_by_similarity_descending_equals_distance_ascending():
    q = rng.normal(size=(8, 31))
    x = rng.normal(size=(50, 8, 31))
    w = rng.random(8)
    w[w < 0.3] = 0
    assert np.array_equal(
        np.argsort(-weighted_canberra_similarity(q, x, w)), np.argsort(weighted_canberra(q, x, w))
    )
    qs, xs = q * 0.05, x * 0.05  # Eq. 1 inside its root stays positive for GIST-sized values
    assert np.array_equal(
        np.argsort(-weighted_euclidean_similarity(qs, xs, w)),
        np.argsort(weighted_sq_euclidean(qs, xs, w)),
    )


def test_unweighted_baselines_and_bad_weights():
    q, x = rng.normal(size=(3, 4)), rng.normal(size=(2, 3, 4))
    np.testing.assert_allclose(weighted_canberra(q, x), weighted_canberra(q, x, np.ones(3)))
    with pytest.raises(ValueError, match="expected 3 cells, got 2"):
        weighted_canberra(q, x, np.ones(2))


def test_histogram_intersection():
    q = np.array([0.2, 0.3, 0.5])
    x = np.array([[0.2, 0.3, 0.5], [1.0, 0.0, 0.0], [0.0, 0.5, 0.5]])
    np.testing.assert_allclose(histogram_intersection(q, x), [1.0, 0.2, 0.8])

"""The updated kappa trackers agree with the exact kappa of the swapped plans."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.sparse.kappa_tracking import (
    DenseKappa,
    InverseKappa,
    SpectralKappa,
    make_tracker,
)
from cgstore.btfstore.sparse.sampling_plans import kappa_exact, optimise_plan
from sparse_helpers import orthonormal


@pytest.mark.parametrize(("n", "r", "k"), [(80, 1, 12), (80, 4, 12), (40, 1, 30), (300, 9, 60)])
def test_trackers_follow_the_exact_kappa_through_swaps(n, r, k):
    # (40, 1, 30): 32 of 40 rows of an orthonormal basis, so G = I - (8 rank-one terms)
    # has eigenvalue 1 with multiplicity ~22: clustered poles for the spectral counts
    rng = np.random.default_rng(0)
    A = orthonormal(n * r, k, seed=3).reshape(n, r, k)
    chosen = list(rng.choice(n, 2 + k // r, replace=False))
    G = sum(A[c].T @ A[c] for c in chosen)
    trackers = [DenseKappa(G), InverseKappa(G), SpectralKappa(G)]
    for step in range(40):
        i = int(rng.integers(len(chosen)))
        new = int(rng.choice([u for u in range(n) if u not in chosen]))
        trial = chosen.copy()
        trial[i] = new
        exact = kappa_exact(A[trial].reshape(-1, k))
        scores = [t.propose(A[chosen[i]], A[new]) for t in trackers]
        for t, s in zip(trackers, scores, strict=True):
            assert s[0] == 0
            # ARPACK's tolerance is on the residual: Lanczos is the least accurate
            assert s[1] == pytest.approx(exact, rel=1e-6 if t is trackers[1] else 1e-9), t.name
        assert scores[2][1] == pytest.approx(scores[0][1], rel=1e-10)  # spectral vs dense
        if step % 2 == 0:
            for t, s in zip(trackers, scores, strict=True):
                t.accept(s)
            chosen = trial


def test_spectral_bound_gives_exact_accepts_and_true_lower_bounds():
    """With ``bound``, a score at or below it is exact; one above it is a lower bound."""
    rng = np.random.default_rng(5)
    n, k = 200, 40
    A = orthonormal(n, k, seed=7).reshape(n, 1, k)
    chosen = list(rng.choice(n, 60, replace=False))
    G = sum(A[c].T @ A[c] for c in chosen)
    spec = SpectralKappa(G)
    score = spec.score
    n_early = 0
    for _ in range(150):
        i = int(rng.integers(len(chosen)))
        new = int(rng.choice([u for u in range(n) if u not in chosen]))
        trial = chosen.copy()
        trial[i] = new
        exact = kappa_exact(A[trial].reshape(-1, k))
        s = spec.propose(A[chosen[i]], A[new], bound=score)
        if s <= score:
            assert s[1] == pytest.approx(exact, rel=1e-10)
            spec.accept(s)
            score, chosen = s, trial
        else:
            assert score[1] < s[1] <= exact * (1 + 1e-10)
            n_early += s[1] < exact * (1 - 1e-6)
    assert n_early > 0  # the early reject was exercised


def test_singular_start_is_scored_like_the_dense_tracker():
    U = orthonormal(40, 6, seed=1)
    G = U[:3].T @ U[:3]  # rank 3 < 6
    t = make_tracker(G, "spectral")
    assert isinstance(t, SpectralKappa) and t.score[0] == 3
    assert t.score[1] == pytest.approx(DenseKappa(G).score[1], rel=1e-10)
    # auto: dense for small k or for swaps of many rows (whole dome views), spectral otherwise
    G400 = np.eye(400)
    assert isinstance(make_tracker(G400, "auto", dense_max=64), SpectralKappa)
    assert isinstance(make_tracker(G400, "auto", dense_max=512), DenseKappa)
    assert isinstance(make_tracker(G400, "auto", rows_per_swap=9), DenseKappa)  # 3x3 ABTFs
    with pytest.raises(np.linalg.LinAlgError):
        make_tracker(G, "woodbury")
    with pytest.raises(ValueError, match="unknown kappa method"):
        make_tracker(G, "lanczos")


def test_both_methods_make_the_same_plan():
    U = orthonormal(8 * 8, 10, seed=2)
    a = optimise_plan(U, 14, n_light=8, n_view=8, steps=150, seed=4, kappa_method="dense")
    b = optimise_plan(U, 14, n_light=8, n_view=8, steps=150, seed=4, kappa_method="woodbury")
    c = optimise_plan(U, 14, n_light=8, n_view=8, steps=150, seed=4, kappa_method="spectral")
    assert b.report.kappa_method == "woodbury-lanczos"
    assert c.report.kappa_method == "spectral"
    for other in (b, c):
        np.testing.assert_array_equal(a.light, other.light)
        np.testing.assert_array_equal(a.view, other.view)
        assert a.report.accepted == other.report.accepted

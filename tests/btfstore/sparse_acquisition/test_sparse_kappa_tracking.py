"""The updated kappa trackers agree with the exact kappa of the swapped plans."""

from __future__ import annotations

import numpy as np
import pytest
from sparse_helpers import orthonormal

from btfstore.kappa_tracking import DenseKappa, InverseKappa, make_tracker
from btfstore.sampling_plans import kappa_exact, optimise_plan


@pytest.mark.parametrize("r", [1, 4])
def test_trackers_follow_the_exact_kappa_through_swaps(r):
    rng = np.random.default_rng(0)
    n, k = 80, 12
    A = orthonormal(n * r, k, seed=3).reshape(n, r, k)
    chosen = list(rng.choice(n, 2 + k // r, replace=False))
    G = sum(A[c].T @ A[c] for c in chosen)
    dense, wood = DenseKappa(G), InverseKappa(G)
    for step in range(30):
        i = int(rng.integers(len(chosen)))
        new = int(rng.choice([u for u in range(n) if u not in chosen]))
        trial = chosen.copy()
        trial[i] = new
        exact = kappa_exact(A[trial].reshape(-1, k))
        sd = dense.propose(A[chosen[i]], A[new])
        sw = wood.propose(A[chosen[i]], A[new])
        assert sd[1] == pytest.approx(exact, rel=1e-8)
        assert sw[1] == pytest.approx(exact, rel=1e-8)
        if step % 2 == 0:
            dense.accept(sd)
            wood.accept(sw)
            chosen = trial


def test_singular_start_uses_the_dense_score():
    U = orthonormal(40, 6, seed=1)
    G = U[:3].T @ U[:3]  # rank 3 < 6
    t = make_tracker(G, "auto", dense_max=2)
    assert isinstance(t, DenseKappa) and t.score[0] == 3
    with pytest.raises(np.linalg.LinAlgError):
        make_tracker(G, "woodbury")


def test_both_methods_make_the_same_plan():
    U = orthonormal(8 * 8, 10, seed=2)
    a = optimise_plan(U, 14, n_light=8, n_view=8, steps=150, seed=4, kappa_method="dense")
    b = optimise_plan(U, 14, n_light=8, n_view=8, steps=150, seed=4, kappa_method="woodbury")
    assert b.report.kappa_method == "woodbury-lanczos"
    np.testing.assert_array_equal(a.light, b.light)
    np.testing.assert_array_equal(a.view, b.view)
    assert a.report.accepted == b.report.accepted

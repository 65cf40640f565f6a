"""AP@k normalisations against trec_eval, bootstrap intervals and paired tests against scipy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import pytrec_eval
from cgstore.formats.errors import ParameterError
from cgstore.retrieval.metrics import AP_NORMALISATIONS, average_precision_at_k, precision_at_k
from cgstore.retrieval.significance import (
    bootstrap_ci,
    paired_randomisation_test,
    paired_t_test,
)
from scipy import stats
from trec_runs import random_run


def _random_run(seed, n_q=8, n_docs=60, depth=40):
    return random_run(seed, n_q=n_q, n_docs=n_docs, depth=depth, min_relevant=1, max_relevant=30)


@pytest.mark.parametrize("seed", range(3))
def test_every_ap_normalisation_follows_from_trec_eval(seed):
    """trec_eval gives sum/R (map_cut) and P@k; the other divisors follow from them."""
    qrels, run, rel, n_rel = _random_run(seed)
    ref = pytrec_eval.RelevanceEvaluator(qrels, {"P.5,10,30", "map_cut.5,10,30"}).evaluate(run)
    for k in (5, 10, 30):
        got = {n: average_precision_at_k(rel, n_rel, k, n) for n in AP_NORMALISATIONS}
        p = precision_at_k(rel, k)
        for q in range(len(n_rel)):
            r = ref[f"q{q}"]
            total = r[f"map_cut_{k}"] * n_rel[q]  # the sum of precisions at the hits
            hits = r[f"P_{k}"] * k
            assert p[q] == pytest.approx(r[f"P_{k}"], abs=1e-12)
            assert got["R"][q] == pytest.approx(r[f"map_cut_{k}"], abs=1e-12)
            assert got["min(k,R)"][q] == pytest.approx(total / min(k, n_rel[q]), abs=1e-12)
            assert got["hits"][q] == pytest.approx(total / hits if hits else 0.0, abs=1e-12)
    with pytest.raises(ParameterError, match="AP normalisation 'mean'"):
        average_precision_at_k(rel, n_rel, 5, "mean")


def test_bootstrap_interval_matches_scipy_and_is_seeded():
    x = np.random.default_rng(1).random(120)
    ours = bootstrap_ci(x, n_resamples=20_000, seed=3)
    ref = stats.bootstrap(
        (x,), np.mean, n_resamples=20_000, method="percentile", random_state=3
    ).confidence_interval
    assert ours.mean == pytest.approx(x.mean())
    assert ours.low == pytest.approx(ref.low, abs=0.004)
    assert ours.high == pytest.approx(ref.high, abs=0.004)
    # closed form check: normal approximation of the mean's spread
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert (ours.high - ours.low) / 2 == pytest.approx(half, rel=0.08)
    assert bootstrap_ci(x, seed=3) == bootstrap_ci(x, seed=3)
    assert bootstrap_ci(x, seed=3) != bootstrap_ci(x, seed=4)
    with pytest.raises(ParameterError, match="no values"):
        bootstrap_ci(np.array([]))


def test_randomisation_test_equals_exact_enumeration():
    rng = np.random.default_rng(5)
    a, b = rng.random(11), rng.random(11) - 0.15
    d = a - b
    flips = np.array(list(itertools.product((-1, 1), repeat=d.size)))
    exact = float(np.mean(np.abs((flips * d).mean(axis=1)) >= abs(d.mean()) - 1e-12))
    p = paired_randomisation_test(a, b, n_resamples=40_000, seed=0)
    assert p == pytest.approx(exact, abs=0.006)
    assert paired_randomisation_test(a, a, n_resamples=500) == 1.0  # no difference at all


def test_paired_t_test_matches_scipy():
    rng = np.random.default_rng(2)
    a = rng.random(30)
    b = a - 0.05 + 0.1 * rng.standard_normal(30)
    t, p = paired_t_test(a, b)
    ref = stats.ttest_rel(a, b)
    assert t == pytest.approx(ref.statistic, rel=1e-10)
    assert p == pytest.approx(ref.pvalue, rel=1e-10)
    assert paired_t_test(a, a) == (0.0, 1.0)
    assert paired_t_test(np.full(5, 0.5), np.full(5, 0.25)) == (np.inf, 0.0)

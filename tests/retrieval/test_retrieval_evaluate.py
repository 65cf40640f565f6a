"""P@k and AP@k against pytrec_eval (trec_eval), and the paper's protocol on a tiny index."""

from __future__ import annotations

import numpy as np
import pytest
import pytrec_eval
from cgstore.formats.errors import StoreError
from cgstore.retrieval.describe import query_weights
from cgstore.retrieval.evaluate import (
    average_precision_at_k,
    evaluate_index,
    format_table,
    precision_at_k,
)
from cgstore.retrieval.index import read_index
from cgstore.retrieval.similarity import weighted_canberra, weighted_sq_euclidean
from trec_runs import random_run


@pytest.mark.parametrize("seed", range(4))
def test_precision_and_ap_match_trec_eval(seed):
    n_q, depth = 6, 40
    qrels, run, rel, n_rel = random_run(
        seed, n_q=n_q, n_docs=80, depth=depth, min_relevant=0, max_relevant=25
    )
    ev = pytrec_eval.RelevanceEvaluator(qrels, {"P.10,30", "map_cut.10,30"})
    ref = ev.evaluate(run)
    for k in (10, 30):
        p = precision_at_k(rel, k)
        ap = average_precision_at_k(rel, np.array(n_rel), k)
        for q in range(n_q):
            assert p[q] == pytest.approx(ref[f"q{q}"][f"P_{k}"], abs=1e-12)
            assert ap[q] == pytest.approx(ref[f"q{q}"][f"map_cut_{k}"], abs=1e-12)


def _brute_precision(a, params, desc, va, domain, k):
    """Independent path: rank with the reference similarity functions, no search code."""
    labels, domains = a["label"], a["domain"]
    db = a[desc].astype(np.float64)
    db = db.reshape(len(db), db.shape[1], -1)
    dist = weighted_canberra if desc == "nhog" else weighted_sq_euclidean
    out = []
    for i in np.flatnonzero(domains == domain):
        w = query_weights(a["weights"][i], desc, params) if va else None
        d = dist(db[i], db, w)
        d[i] = np.inf
        order = np.lexsort((np.arange(len(d)), d))[:k]
        out.append(np.mean(labels[order] == labels[i]))
    return float(np.mean(out))


@pytest.mark.parametrize("method", ["nhog", "va-nhog", "gist", "va-gist"])
def test_evaluate_index_equals_brute_force(tiny_index, method):
    _, out = tiny_index
    params, a = read_index(out)
    rows = evaluate_index(out, query_domains=("sketch",), ks=(3, 5), methods=(method,))
    assert len(rows) == 1 and rows[0].n_queries == 6
    desc, va = method.removeprefix("va-"), method.startswith("va-")
    for k in (3, 5):
        assert rows[0].precision[k] == pytest.approx(
            _brute_precision(a, params, desc, va, "sketch", k)
        )


def test_evaluate_every_method_and_table(tiny_index):
    _, out = tiny_index
    rows = evaluate_index(out, ks=(5,))
    methods = {r.method for r in rows}
    assert methods == {
        "spsift",
        "va-spsift",
        "gist",
        "va-gist",
        "nhog",
        "va-nhog",
        "fhog",
        "va-fhog",
    }
    assert {r.query_domain for r in rows} == {"photo", "sketch"}
    for r in rows:
        assert 0 <= r.precision[5] <= 1 and 0 <= r.average_precision[5] <= 1
        # AP@5 <= P@5 * 5 / R with R = 5 relevant (6 images per class minus the query)
        assert r.average_precision[5] <= r.precision[5] + 1e-12
    table = format_table(rows, (5,))
    assert "| VA-SP-SIFT |" in table and "Queries: sketch (6 images)" in table


def test_evaluate_errors(tiny_index):
    _, out = tiny_index
    with pytest.raises(StoreError, match="no images of query domain cartoon"):
        evaluate_index(out, query_domains=("cartoon",))
    with pytest.raises(StoreError, match="no descriptor for sift"):
        evaluate_index(out, methods=("sift",))


def test_distractors_are_never_relevant_nor_queries(tmp_path, tiny_params):
    from dataclasses import replace

    from cgstore.retrieval.index import build_index
    from retrieval_trees import make_tree

    tree = make_tree(tmp_path / "tree", domains=("photo",), labels=("dog",), n=3)
    noise = make_tree(tmp_path / "noise", domains=("photo",), labels=("dog",), n=6)
    for f in sorted((noise / "photo" / "dog").iterdir())[:3]:
        f.unlink()  # keep 3 other dog photos, used as unlabelled distractors
    out = tmp_path / "ix.h5"
    params = replace(tiny_params, descriptors=("gist",))
    build_index([tree], out, params=params, distractors=[noise], workers=1)
    _, a = read_index(out)
    assert sorted(a["domain"].tolist()) == ["distractor"] * 3 + ["photo"] * 3
    rows = evaluate_index(out, ks=(2, 5), methods=("gist",))
    assert [r.query_domain for r in rows] == ["photo"] and rows[0].n_queries == 3
    # 2 relevant per query; at k = 5 both are among the 5 other images
    assert rows[0].precision[5] == pytest.approx(2 / 5)
    assert rows[0].average_precision[5] <= 1.0

"""The evaluation protocol: cross-domain ranking, near-duplicates, intervals, VA tests, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cgstore.formats.errors import ParameterError, StoreError
from cgstore.retrieval.describe import query_weights
from cgstore.retrieval.duplicates import near_duplicate_groups
from cgstore.retrieval.evaluate import evaluate
from cgstore.retrieval.index import read_index, write_index
from cgstore.retrieval.similarity import weighted_canberra, weighted_sq_euclidean
from cgstore.tools.cli import main


def _brute(a, params, desc, va, domain, k, allowed=None, groups=None, skip_unscored=False):
    """Independent ranking: reference distances, masks applied by hand; (P@k, AP@k / R) means.

    With ``groups``, the query's own group is never ranked and every other group counts
    once, at its first member.
    """
    labels, domains = a["label"], a["domain"]
    db = a[desc].astype(np.float64)
    db = db.reshape(len(db), db.shape[1], -1)
    dist = weighted_canberra if desc == "nhog" else weighted_sq_euclidean
    ps, aps = [], []
    for i in np.flatnonzero(domains == domain):
        w = query_weights(a["weights"][i], desc, params) if va else None
        d = dist(db[i], db, w)
        ok = np.ones(len(d), bool) if allowed is None else allowed(domains, domain).copy()
        ok[i] = False
        g = np.arange(len(d)) if groups is None else groups
        ok &= g != g[i]
        order, seen = [], set()
        for j in np.lexsort((np.arange(len(d)), d)):
            if ok[j] and g[j] not in seen:
                seen.add(g[j])
                order.append(j)
        order = order[:k]
        rel = labels[order] == labels[i]
        r = len(set(g[(labels == labels[i]) & ok].tolist()))
        if skip_unscored and r == 0:
            continue
        ps.append(rel.sum() / k)
        aps.append(sum(rel[: n + 1].sum() / (n + 1) for n in range(len(rel)) if rel[n]) / r)
    return float(np.mean(ps)), float(np.mean(aps))


@pytest.mark.parametrize("method", ["nhog", "va-gist"])
def test_cross_domain_ranking_equals_brute_force(tiny_index, method):
    _, out = tiny_index
    params, a = read_index(out)
    desc, va = method.removeprefix("va-"), method.startswith("va-")
    cross = evaluate(
        out, query_domains=("sketch",), ks=(3,), methods=(method,), exclude_query_domain=True
    )
    target = evaluate(
        out, query_domains=("sketch",), ks=(3,), methods=(method,), target_domains=("photo",)
    )
    p, ap = _brute(a, params, desc, va, "sketch", 3, allowed=lambda d, q: d != q)
    for ev in (cross, target):
        (row,) = ev.rows
        assert row.precision[3] == pytest.approx(p) and row.average_precision[3] == pytest.approx(
            ap
        )
    assert "own domain excluded" in cross.settings["ranked"]
    same = evaluate(
        out, query_domains=("sketch",), ks=(3,), methods=(method,), target_domains=("sketch",)
    )
    p_same, _ = _brute(a, params, desc, va, "sketch", 3, allowed=lambda d, q: d == q)
    assert same.rows[0].precision[3] == pytest.approx(p_same)


def test_intervals_and_paired_va_comparisons(tiny_index):
    _, out = tiny_index
    ev = evaluate(out, ks=(3, 5), methods=("nhog", "va-nhog", "gist"), n_resamples=2000, seed=1)
    rows = {(r.query_domain, r.method): r for r in ev.rows}
    for r in ev.rows:
        for k in (3, 5):
            lo, hi = r.interval[f"P@{k}"]
            assert lo <= r.precision[k] <= hi
            assert np.mean(r.per_query[f"P@{k}"]) == pytest.approx(r.precision[k])
    # one comparison per domain and metric, only where both VA and plain ran (not GIST)
    assert {(c.query_domain, c.descriptor) for c in ev.comparisons} == {
        ("photo", "nhog"),
        ("sketch", "nhog"),
    }
    assert len(ev.comparisons) == 2 * 4
    for c in ev.comparisons:
        va, plain = rows[(c.query_domain, "va-nhog")], rows[(c.query_domain, "nhog")]
        diff = np.subtract(va.per_query[c.metric], plain.per_query[c.metric])
        assert c.gain == pytest.approx(diff.mean())
        assert c.gain_low <= c.gain <= c.gain_high
        assert 0 < c.p_randomisation <= 1 and 0 <= c.p_t_test <= 1
    again = evaluate(out, ks=(3, 5), methods=("nhog", "va-nhog", "gist"), n_resamples=2000, seed=1)
    assert again.to_json() == ev.to_json()  # seeded: reproducible
    md = ev.to_markdown()
    assert "AP@k divided by R" in md and "| sketch | NHOG | P@3 |" in md


def test_near_duplicates_are_found_and_collapsed(tiny_index, tmp_path):
    _, out = tiny_index
    params, a = read_index(out)
    # a second copy of image 0 (another file name, same pixels): a near-duplicate pair
    rows = {k: np.concatenate([v, v[:1]]) for k, v in a.items() if k != "vocabulary"}
    rows["source"] = rows["source"].astype(object)
    rows["source"][-1] = str(rows["source"][0]) + ".copy.jpg"
    rows["vocabulary"] = a["vocabulary"]
    dup = tmp_path / "dup.h5"
    write_index(dup, params, rows)
    _, b = read_index(dup)
    groups = near_duplicate_groups(b, ratio=0.01)
    assert groups[0] == groups[-1] and np.unique(groups).size == len(groups) - 1
    domain = str(b["domain"][0])
    kept = evaluate(dup, query_domains=(domain,), ks=(3,), methods=("nhog",), duplicates="report")
    assert kept.settings["duplicate_groups"] >= 1
    assert f"({kept.settings['duplicate_groups']} groups of" in kept.to_markdown()
    coll = evaluate(
        dup,
        query_domains=(domain,),
        ks=(3,),
        methods=("nhog",),
        duplicates="collapse",
        duplicate_ratio=0.01,
    )
    p, ap = _brute(b, params, "nhog", False, domain, 3, groups=groups)
    assert coll.rows[0].precision[3] == pytest.approx(p)
    assert coll.rows[0].average_precision[3] == pytest.approx(ap)
    # without collapsing the copy is a free hit for its twin
    assert kept.rows[0].precision[3] >= coll.rows[0].precision[3]


def test_protocol_errors(tiny_index):
    _, out = tiny_index
    with pytest.raises(ParameterError, match="AP normalisation 'mean'"):
        evaluate(out, ap_normalisation="mean")
    with pytest.raises(ParameterError, match="duplicates 'drop'"):
        evaluate(out, duplicates="drop")
    with pytest.raises(StoreError, match="no images of target domain cartoon"):
        evaluate(out, target_domains=("cartoon",))


def test_evaluate_cli_json_and_markdown(tiny_index, capsys):
    _, out = tiny_index
    args = [
        "index",
        "evaluate",
        str(out),
        "-k",
        "3",
        "--methods",
        "nhog,va-nhog",
        "--resamples",
        "500",
        "--cross-domain",
        "--ap-normalisation",
        "min(k,R)",
    ]
    assert main([*args, "--json", "--per-query"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["ap_normalisation"] == "min(k,R)"
    assert {r["method"] for r in doc["rows"]} == {"nhog", "va-nhog"}
    assert len(doc["rows"][0]["per_query"]["P@3"]) == doc["rows"][0]["n_queries"] == 6
    assert {c["metric"] for c in doc["comparisons"]} == {"P@3", "AP@3"}
    assert main(args) == 0
    md = capsys.readouterr().out
    assert "AP@k divided by min(k,R)" in md and "own domain excluded" in md
    assert "| VA-NHOG | " in md and "p rand." in md
    assert main([*args[:3], "--ap-normalisation", "mean"]) == 2  # usage error


def test_a_query_with_nothing_relevant_to_rank_is_left_out(tiny_index, tmp_path):
    _, out = tiny_index
    params, a = read_index(out)
    rows = {k: v.copy() for k, v in a.items()}
    first_sketch = int(np.flatnonzero(a["domain"] == "sketch")[0])
    rows["label"] = rows["label"].astype(object)
    rows["label"][first_sketch] = "cat"  # a class no photo holds
    path = tmp_path / "cat.h5"
    write_index(path, params, rows)
    ev = evaluate(
        path, query_domains=("sketch",), ks=(3,), methods=("nhog",), exclude_query_domain=True
    )
    assert ev.rows[0].n_queries == 5 and ev.settings["unscored_queries"] == {"sketch": 1}
    p, _ = _brute(
        read_index(path)[1],
        params,
        "nhog",
        False,
        "sketch",
        3,
        allowed=lambda d, q: d != q,
        skip_unscored=True,
    )
    assert ev.rows[0].precision[3] == pytest.approx(p)

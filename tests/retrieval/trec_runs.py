"""Random qrels and runs for checking metrics against trec_eval (seeded)."""

from __future__ import annotations

import numpy as np


def random_run(seed, *, n_q, n_docs, depth, min_relevant, max_relevant):
    """``(qrels, run, rel, n_rel)``: trec_eval dicts and the same judgements as arrays.

    ``rel`` is (n_q, depth) bool (relevance of each ranked document), ``n_rel``
    the number of relevant documents per query, drawn in ``[min, max)``.
    """
    rng = np.random.default_rng(seed)
    qrels, run, rel_rows, n_rel = {}, {}, [], []
    for q in range(n_q):
        count = rng.integers(min_relevant, max_relevant)
        relevant = set(rng.choice(n_docs, count, replace=False).tolist())
        ranking = rng.permutation(n_docs)[:depth]
        qrels[f"q{q}"] = {f"d{d}": int(d in relevant) for d in range(n_docs)}
        run[f"q{q}"] = {f"d{d}": float(depth - r) for r, d in enumerate(ranking)}
        rel_rows.append([d in relevant for d in ranking])
        n_rel.append(len(relevant))
    return qrels, run, np.array(rel_rows), np.array(n_rel)

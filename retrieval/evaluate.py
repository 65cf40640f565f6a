"""Retrieval evaluation: precision@k and AP@k, and the paper's protocol on an index.

Relevance is "same class label", the query itself excluded; distractors
(label ``""``) are never relevant. ``AP@k`` follows trec_eval's ``map_cut_k``:
the sum of the precisions at the ranks <= k of the relevant results, divided
by the number R of relevant items in the index (not by min(R, k)).
``P@k`` divides the relevant results among the top k by k. de Melo et al.'s
tables fall from k = 10 to k = 30 -- the behaviour of precision at k with
R >= 30 -- so :func:`evaluate_index` reports both.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from cgstore.formats.errors import FormatError, StoreError

from .describe import METRIC_OF, query_weights, va_sp_sift
from .imageio import read_image, sha256_file
from .index import DEFAULT_GROUP, DISTRACTOR_LABEL, read_index
from .search import search

#: Methods in the order of the paper's tables.
METHODS = ("spsift", "va-spsift", "gist", "va-gist", "nhog", "va-nhog", "fhog", "va-fhog")
#: Display names used in tables.
DISPLAY = {
    "spsift": "SP-SIFT",
    "va-spsift": "VA-SP-SIFT",
    "gist": "GIST",
    "va-gist": "VA-GIST",
    "nhog": "NHOG",
    "va-nhog": "VA-NHOG",
    "fhog": "FHOG",
    "va-fhog": "VA-FHOG",
}


def precision_at_k(relevance: np.ndarray, k: int) -> np.ndarray:
    """P@k of each query from ranked relevance flags (queries, >= k).

    Examples
    --------
    >>> precision_at_k(np.array([[1, 0, 1, 0]], bool), 2).tolist()
    [0.5]
    """
    rel = np.asarray(relevance, dtype=bool)[:, :k]
    return rel.sum(axis=1) / float(k)


def average_precision_at_k(relevance: np.ndarray, n_relevant: np.ndarray, k: int) -> np.ndarray:
    """AP@k (trec_eval ``map_cut_k``) of each query; 0 where nothing is relevant.

    Parameters
    ----------
    relevance
        (queries, >= k) bool, in rank order.
    n_relevant
        (queries,) number R of relevant items in the index for each query.

    Examples
    --------
    >>> average_precision_at_k(np.array([[1, 0, 1]], bool), np.array([4]), 3).round(4).tolist()
    [0.4167]
    """
    rel = np.asarray(relevance, dtype=bool)[:, :k]
    ranks = np.arange(1, rel.shape[1] + 1)
    prec = np.cumsum(rel, axis=1) / ranks
    total = (prec * rel).sum(axis=1)
    r = np.asarray(n_relevant, dtype=np.float64)
    return np.divide(total, r, out=np.zeros_like(total), where=r > 0)


@dataclass
class EvaluationRow:
    """Scores of one method for queries of one domain."""

    method: str
    query_domain: str
    n_queries: int
    precision: dict[int, float] = field(default_factory=dict)
    average_precision: dict[int, float] = field(default_factory=dict)


def _query_vectors(
    method: str,
    qidx: np.ndarray,
    arrays: dict[str, np.ndarray],
    params: object,
) -> tuple[np.ndarray, np.ndarray | None]:
    desc = method.removeprefix("va-")
    va = method.startswith("va-")
    if desc == "spsift" and va:
        out = []
        for i in qidx:
            src = Path(str(arrays["source"][i]))
            if not src.exists():
                raise StoreError(
                    f"{src}: VA-SP-SIFT re-describes the query image, which is missing"
                )
            if sha256_file(src) != str(arrays["checksum"][i]):
                raise FormatError(f"{src}: changed since it was indexed (checksum differs)")
            out.append(
                va_sp_sift(read_image(src), arrays["weights"][i], params, arrays["vocabulary"])
            )
        return np.asarray(out, dtype=np.float32), None
    q = np.asarray(arrays[desc][qidx], dtype=np.float32)
    if desc == "gist":
        q = q.reshape(q.shape[0], q.shape[1], -1)
    if not va:
        return q, None
    w = np.stack([query_weights(arrays["weights"][i], desc, params) for i in qidx])
    return q, w


def rank_queries(
    method: str,
    qidx: np.ndarray,
    arrays: dict[str, np.ndarray],
    params: object,
    k: int,
) -> np.ndarray:
    """Top-k image indices (queries, k) of ``method`` for the database images ``qidx``."""
    desc = method.removeprefix("va-")
    q, w = _query_vectors(method, qidx, arrays, params)
    db = arrays[desc]
    if desc == "gist":
        db = db.reshape(db.shape[0], db.shape[1], -1)
    res = search(q, db, metric=METRIC_OF[desc], k=k, weights=w, exclude=qidx)
    return res.indices


def evaluate_index(
    path: str | os.PathLike,
    *,
    group: str = DEFAULT_GROUP,
    query_domains: tuple[str, ...] | None = None,
    ks: tuple[int, ...] = (10, 30),
    methods: tuple[str, ...] | None = None,
) -> list[EvaluationRow]:
    """The paper's protocol: each image of a query domain queries the whole index.

    Parameters
    ----------
    path, group
        The index.
    query_domains
        Domains whose images are the queries (default: every domain except
        distractors); one row per method and domain.
    ks
        Cut-offs.
    methods
        From :data:`METHODS` (default: every method the index supports).

    Returns
    -------
    list of EvaluationRow
    """
    params, arrays = read_index(path, group)
    available = [m for m in METHODS if m.removeprefix("va-") in arrays]
    methods = tuple(methods) if methods else tuple(available)
    missing = [m for m in methods if m not in available]
    if missing:
        raise StoreError(
            f"{path}: the index has no descriptor for {', '.join(missing)}; "
            f"it supports {', '.join(available)}"
        )
    labels = arrays["label"].astype(str)
    domains = arrays["domain"].astype(str)
    if query_domains is None:
        query_domains = tuple(sorted(set(domains) - {"distractor"}))
    unknown = sorted(set(query_domains) - set(domains))
    if unknown:
        raise StoreError(
            f"{path}: no images of domain {', '.join(unknown)}; "
            f"domains are {', '.join(sorted(set(domains)))}"
        )
    kmax = max(ks)
    rows: list[EvaluationRow] = []
    counts = {lab: int((labels == lab).sum()) for lab in set(labels)}
    for dom in query_domains:
        qidx = np.flatnonzero((domains == dom) & (labels != DISTRACTOR_LABEL))
        if qidx.size == 0:
            continue
        n_rel = np.array([counts[labels[i]] - 1 for i in qidx])
        for method in methods:
            top = rank_queries(method, qidx, arrays, params, kmax)
            rel = (top >= 0) & (labels[np.maximum(top, 0)] == labels[qidx][:, None])
            row = EvaluationRow(method, dom, int(qidx.size))
            for k in ks:
                row.precision[k] = float(precision_at_k(rel, k).mean())
                row.average_precision[k] = float(average_precision_at_k(rel, n_rel, k).mean())
            rows.append(row)
    return rows


def format_table(rows: list[EvaluationRow], ks: tuple[int, ...]) -> str:
    """Markdown tables shaped like the paper's Tables 1-3 (one per query domain)."""
    out = []
    for dom in dict.fromkeys(r.query_domain for r in rows):
        sub = [r for r in rows if r.query_domain == dom]
        head = " | ".join([f"P@{k}" for k in ks] + [f"AP@{k}" for k in ks])
        out.append(f"Queries: {dom} ({sub[0].n_queries} images)\n")
        out.append(f"| method | {head} |")
        out.append("|---" * (1 + 2 * len(ks)) + "|")
        for r in sub:
            vals = [f"{r.precision[k]:.3f}" for k in ks] + [
                f"{r.average_precision[k]:.3f}" for k in ks
            ]
            out.append(f"| {DISPLAY.get(r.method, r.method)} | " + " | ".join(vals) + " |")
        out.append("")
    return "\n".join(out)

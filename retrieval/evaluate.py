"""The paper's protocol on an index: per-query P@k and AP@k, intervals and paired tests.

Every image of a query domain queries the index; the query itself is never a
result. Relevance is "same class label"; distractors (label ``""``) are never
relevant nor queries. Options a reviewer asks for:

* ``target_domains`` / ``exclude_query_domain``: rank only images of the given
  domains, or of every domain but the query's (a same-domain match says nothing
  about cross-domain retrieval); R counts only relevant images that can be ranked;
* ``duplicates="collapse"``: images of one near-duplicate group
  (:mod:`retrieval.duplicates`) count once, at the best rank of any member,
  and the query's own group is left out of its ranking and of R;
* ``ap_normalisation``: the divisor of AP@k (:data:`retrieval.metrics.AP_NORMALISATIONS`).

Scores are means over queries with a seeded percentile bootstrap interval;
each VA method is compared with its plain counterpart on the same queries
(paired randomisation test and paired t-test, as ``ranx.compare`` reports).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from cgstore.formats.errors import FormatError, ParameterError, StoreError

from .describe import METRIC_OF, query_weights, va_sp_sift
from .imageio import read_image, sha256_file
from .index import DEFAULT_GROUP, DISTRACTOR_LABEL, read_index
from .metrics import AP_NORMALISATIONS, average_precision_at_k, precision_at_k
from .search import search
from .significance import bootstrap_ci, paired_randomisation_test, paired_t_test

__all__ = [
    "AP_NORMALISATIONS",
    "Comparison",
    "Evaluation",
    "EvaluationRow",
    "average_precision_at_k",
    "evaluate",
    "evaluate_index",
    "format_table",
    "precision_at_k",
]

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


@dataclass
class EvaluationRow:
    """Scores of one method for the queries of one domain (means over queries).

    ``precision[k]`` and ``average_precision[k]`` are means; ``interval`` maps
    ``"P@k"`` / ``"AP@k"`` to the bootstrap (low, high); ``per_query`` holds
    the per-query values in query order (``queries`` names them).
    """

    method: str
    query_domain: str
    n_queries: int
    precision: dict[int, float] = field(default_factory=dict)
    average_precision: dict[int, float] = field(default_factory=dict)
    interval: dict[str, tuple[float, float]] = field(default_factory=dict)
    per_query: dict[str, list[float]] = field(default_factory=dict)
    queries: list[str] = field(default_factory=list)


@dataclass
class Comparison:
    """VA minus plain for one descriptor, one query domain and one metric, paired by query."""

    query_domain: str
    descriptor: str
    metric: str
    plain: float
    va: float
    gain: float
    gain_low: float
    gain_high: float
    p_randomisation: float
    t_statistic: float
    p_t_test: float
    n_queries: int


@dataclass
class Evaluation:
    """A whole evaluation: rows, paired comparisons and the settings that produced them."""

    rows: list[EvaluationRow]
    comparisons: list[Comparison]
    settings: dict

    def to_json(self, *, per_query: bool = False) -> dict:
        """A JSON-ready document (per-query values only with ``per_query``)."""
        rows = []
        for r in self.rows:
            d = asdict(r)
            d["precision"] = {str(k): v for k, v in r.precision.items()}
            d["average_precision"] = {str(k): v for k, v in r.average_precision.items()}
            d["interval"] = {k: list(v) for k, v in r.interval.items()}
            if not per_query:
                d.pop("per_query")
                d.pop("queries")
            rows.append(d)
        return {
            "settings": self.settings,
            "rows": rows,
            "comparisons": [asdict(c) for c in self.comparisons],
        }

    def to_markdown(self) -> str:
        """Tables in the shape of the paper's Tables 1-3 with intervals, then the VA tests."""
        ks = tuple(self.settings["ks"])
        s = self.settings
        out = [
            f"AP@k divided by {s['ap_normalisation']}; {s['confidence']:.0%} percentile bootstrap "
            f"intervals over queries ({s['n_resamples']} resamples, seed {s['seed']}); "
            f"ranked: {s['ranked']}; near-duplicates: {s['duplicates']}"
            + (
                f" ({s['duplicate_groups']} groups of {s['images_in_duplicate_groups']} images)"
                if "duplicate_groups" in s
                else ""
            )
            + (
                f"; {s['images_without_structure']} images without structure in the index"
                if s.get("images_without_structure")
                else ""
            )
            + ".",
            "",
            format_table(self.rows, ks),
        ]
        if self.comparisons:
            out += [
                "VA minus plain, paired by query (p: two-sided; randomisation test, paired t-test)",
                "",
                "| queries | descriptor | metric | plain | VA | gain [95% CI] | p rand. | p t |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for c in self.comparisons:
                out.append(
                    f"| {c.query_domain} | {DISPLAY.get(c.descriptor, c.descriptor)} | "
                    f"{c.metric} | {c.plain:.3f} | {c.va:.3f} | {c.gain:+.3f} "
                    f"[{c.gain_low:+.3f}, {c.gain_high:+.3f}] | {c.p_randomisation:.4f} | "
                    f"{c.p_t_test:.4f} |"
                )
            out.append("")
        return "\n".join(out)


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


def _judge(
    ranking: np.ndarray,
    q: int,
    labels: np.ndarray,
    rankable: np.ndarray,
    groups: np.ndarray | None,
    depth: int,
) -> tuple[np.ndarray, int]:
    """Relevance flags (depth,) of one query's filtered ranking, and its R."""
    ok = rankable.copy()
    ok[q] = False
    if groups is not None:
        ok &= groups != groups[q]
    rel_pool = ok & (labels == labels[q])
    order = ranking[(ranking >= 0)]
    order = order[ok[order]]
    if groups is not None:  # one entry per group, at its best rank
        _, first = np.unique(groups[order], return_index=True)
        order = order[np.sort(first)]
        n_rel = np.unique(groups[rel_pool]).size
    else:
        n_rel = int(rel_pool.sum())
    flags = np.zeros(depth, dtype=bool)
    hit = labels[order[:depth]] == labels[q]
    flags[: hit.size] = hit
    return flags, n_rel


def _check_methods(path: object, arrays: dict, methods: tuple[str, ...] | None) -> tuple:
    available = [m for m in METHODS if m.removeprefix("va-") in arrays]
    methods = tuple(methods) if methods else tuple(available)
    missing = [m for m in methods if m not in available]
    if missing:
        raise StoreError(
            f"{path}: the index has no descriptor for {', '.join(missing)}; "
            f"it supports {', '.join(available)}"
        )
    return methods


def _check_domains(path: object, domains: np.ndarray, wanted: tuple[str, ...], what: str) -> None:
    unknown = sorted(set(wanted) - set(domains))
    if unknown:
        raise StoreError(
            f"{path}: no images of {what} domain {', '.join(unknown)}; "
            f"domains are {', '.join(sorted(set(domains)))}"
        )


def evaluate(
    path: str | os.PathLike,
    *,
    group: str = DEFAULT_GROUP,
    query_domains: tuple[str, ...] | None = None,
    ks: tuple[int, ...] = (10, 30),
    methods: tuple[str, ...] | None = None,
    target_domains: tuple[str, ...] | None = None,
    exclude_query_domain: bool = False,
    duplicates: str = "keep",
    duplicate_ratio: float = 0.25,
    ap_normalisation: str = "R",
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Evaluation:
    """Evaluate every method with queries from each domain.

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
    target_domains
        Rank only images of these domains (distractors always stay ranked).
    exclude_query_domain
        Rank no image of the query's own domain (cross-domain only).
    duplicates
        ``"keep"`` (every image counts), ``"report"`` (count the near-duplicate
        groups in ``settings``) or ``"collapse"`` (each group counts once).
    duplicate_ratio
        Link threshold of :func:`retrieval.duplicates.near_duplicate_groups`.
    ap_normalisation
        Divisor of AP@k, one of :data:`retrieval.metrics.AP_NORMALISATIONS`.
    confidence, n_resamples, seed
        Bootstrap interval and test settings (queries resampled).

    Returns
    -------
    Evaluation
        Queries with no relevant image among the rankable ones (R = 0, e.g. a
        class that only the query's domain holds, with ``exclude_query_domain``)
        are left out of the means and counted in ``settings["unscored_queries"]``.
    """
    if ap_normalisation not in AP_NORMALISATIONS:
        raise ParameterError(
            f"AP normalisation {ap_normalisation!r}: expected one of {', '.join(AP_NORMALISATIONS)}"
        )
    if duplicates not in ("keep", "report", "collapse"):
        raise ParameterError(f"duplicates {duplicates!r}: expected keep, report or collapse")
    if not ks or min(ks) < 1:
        raise ParameterError(f"cut-offs must be positive integers, got {ks}")
    params, arrays = read_index(path, group)
    methods = _check_methods(path, arrays, methods)
    labels = arrays["label"].astype(str)
    domains = arrays["domain"].astype(str)
    if query_domains is None:
        query_domains = tuple(sorted(set(domains) - {"distractor"}))
    _check_domains(path, domains, tuple(query_domains), "query")
    if target_domains:
        _check_domains(path, domains, tuple(target_domains), "target")
    settings: dict = {
        "ks": list(ks),
        "ap_normalisation": ap_normalisation,
        "confidence": confidence,
        "n_resamples": n_resamples,
        "seed": seed,
        "duplicates": duplicates,
        "ranked": _ranked_text(target_domains, exclude_query_domain),
        "images": int(labels.size),
        "images_without_structure": int(np.count_nonzero(arrays.get("structure", np.array([])))),
        "unscored_queries": {},
    }
    groups = None
    if duplicates != "keep":
        from .duplicates import near_duplicate_groups

        found = near_duplicate_groups(arrays, ratio=duplicate_ratio)
        sizes = np.bincount(found)
        settings["duplicate_ratio"] = duplicate_ratio
        settings["duplicate_groups"] = int((sizes > 1).sum())
        settings["images_in_duplicate_groups"] = int(sizes[sizes > 1].sum())
        settings["duplicate_examples"] = [
            [str(arrays["source"][i]) for i in np.flatnonzero(found == g)]
            for g in np.flatnonzero(sizes > 1)[:20]
        ]
        groups = found if duplicates == "collapse" else None
    kmax = max(ks)
    rows: list[EvaluationRow] = []
    for dom in query_domains:
        qidx = np.flatnonzero((domains == dom) & (labels != DISTRACTOR_LABEL))
        if qidx.size == 0:
            continue
        rankable = np.ones(labels.size, dtype=bool)
        if target_domains:
            rankable = np.isin(domains, list(target_domains)) | (labels == DISTRACTOR_LABEL)
        if exclude_query_domain:
            rankable &= domains != dom
        for method in methods:
            # rank everything: filters (domain, duplicates) then keep the top kmax
            top = rank_queries(method, qidx, arrays, params, labels.size)
            judged = [_judge(top[j], q, labels, rankable, groups, kmax) for j, q in enumerate(qidx)]
            rel = np.array([f for f, _ in judged]).reshape(qidx.size, kmax)
            n_rel = np.array([n for _, n in judged])
            scored = n_rel > 0  # a query with nothing relevant to rank cannot be scored
            settings["unscored_queries"][dom] = int((~scored).sum())
            if scored.any():
                rows.append(
                    _row(
                        method,
                        dom,
                        qidx[scored],
                        arrays,
                        rel[scored],
                        n_rel[scored],
                        ks,
                        settings,
                        ap_normalisation,
                    )
                )
    return Evaluation(rows, compare_va(rows, settings), settings)


def _ranked_text(target_domains: tuple[str, ...] | None, exclude_query_domain: bool) -> str:
    what = f"domains {', '.join(target_domains)}" if target_domains else "all domains"
    return what + (", the query's own domain excluded" if exclude_query_domain else "")


def _row(method, dom, qidx, arrays, rel, n_rel, ks, settings, norm) -> EvaluationRow:
    row = EvaluationRow(method, dom, int(qidx.size))
    row.queries = [str(arrays["source"][i]) for i in qidx]
    for k in ks:
        for name, vals in (
            (f"P@{k}", precision_at_k(rel, k)),
            (f"AP@{k}", average_precision_at_k(rel, n_rel, k, norm)),
        ):
            ci = bootstrap_ci(
                vals,
                confidence=settings["confidence"],
                n_resamples=settings["n_resamples"],
                seed=settings["seed"],
            )
            (row.precision if name[0] == "P" else row.average_precision)[k] = ci.mean
            row.interval[name] = (ci.low, ci.high)
            row.per_query[name] = vals.tolist()
    return row


def compare_va(rows: list[EvaluationRow], settings: dict) -> list[Comparison]:
    """Paired VA-minus-plain comparisons of every (domain, descriptor, metric) both rows have."""
    by = {(r.query_domain, r.method): r for r in rows}
    out = []
    for (dom, method), va in by.items():
        plain = by.get((dom, method.removeprefix("va-")))
        if not method.startswith("va-") or plain is None:
            continue
        for metric, a in va.per_query.items():
            b = np.asarray(plain.per_query[metric])
            a = np.asarray(a)
            ci = bootstrap_ci(
                a - b,
                confidence=settings["confidence"],
                n_resamples=settings["n_resamples"],
                seed=settings["seed"],
            )
            t, p_t = paired_t_test(a, b)
            out.append(
                Comparison(
                    dom,
                    plain.method,
                    metric,
                    float(b.mean()),
                    float(a.mean()),
                    ci.mean,
                    ci.low,
                    ci.high,
                    paired_randomisation_test(
                        a, b, n_resamples=settings["n_resamples"], seed=settings["seed"]
                    ),
                    t,
                    p_t,
                    int(a.size),
                )
            )
    return out


def evaluate_index(path: str | os.PathLike, **options: object) -> list[EvaluationRow]:
    """The rows of :func:`evaluate` (same options), for callers that need no tests."""
    return evaluate(path, **options).rows  # type: ignore[arg-type]


def format_table(rows: list[EvaluationRow], ks: tuple[int, ...]) -> str:
    """Markdown tables shaped like the paper's Tables 1-3 (one per query domain).

    A cell reads ``mean [low, high]`` when the row holds intervals.
    """
    out = []
    for dom in dict.fromkeys(r.query_domain for r in rows):
        sub = [r for r in rows if r.query_domain == dom]
        head = " | ".join([f"P@{k}" for k in ks] + [f"AP@{k}" for k in ks])
        out.append(f"Queries: {dom} ({sub[0].n_queries} images)\n")
        out.append(f"| method | {head} |")
        out.append("|---" * (1 + 2 * len(ks)) + "|")
        for r in sub:
            vals = [_cell(r, f"P@{k}", r.precision[k]) for k in ks] + [
                _cell(r, f"AP@{k}", r.average_precision[k]) for k in ks
            ]
            out.append(f"| {DISPLAY.get(r.method, r.method)} | " + " | ".join(vals) + " |")
        out.append("")
    return "\n".join(out)


def _cell(row: EvaluationRow, name: str, mean: float) -> str:
    if name not in row.interval:
        return f"{mean:.3f}"
    lo, hi = row.interval[name]
    return f"{mean:.3f} [{lo:.3f}, {hi:.3f}]"

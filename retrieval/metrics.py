"""Ranked-list metrics: precision at k and average precision at k, three normalisations.

Relevance arrives as (queries, depth) bool flags in rank order. ``AP@k`` sums
the precisions at the ranks <= k that hold a relevant result; the literature
divides that sum by one of three numbers, and the choice moves values by
factors of 2-5, so it is always named (:data:`AP_NORMALISATIONS`):

* ``"R"``: all R relevant items of the collection (trec_eval ``map_cut_k``);
* ``"min(k,R)"``: the most relevant results a top k can hold (equal to ``"R"``
  when R <= k; with R >= k it is the sum divided by k);
* ``"hits"``: the relevant results actually retrieved in the top k (the mean
  precision at the hits).
"""

from __future__ import annotations

import numpy as np
from cgstore.formats.errors import ParameterError

#: Names of the AP@k normalisations, the default (trec_eval's) first.
AP_NORMALISATIONS = ("R", "min(k,R)", "hits")


def precision_at_k(relevance: np.ndarray, k: int) -> np.ndarray:
    """P@k of each query: relevant results among the top k, divided by k.

    Parameters
    ----------
    relevance
        (queries, depth) bool in rank order; a list shorter than k counts its
        missing ranks as not relevant.

    Examples
    --------
    >>> precision_at_k(np.array([[1, 0, 1, 0]], bool), 2).tolist()
    [0.5]
    """
    rel = np.asarray(relevance, dtype=bool)[:, :k]
    return rel.sum(axis=1) / float(k)


def average_precision_at_k(
    relevance: np.ndarray, n_relevant: np.ndarray, k: int, normalisation: str = "R"
) -> np.ndarray:
    """AP@k of each query; 0 where the divisor is 0.

    Parameters
    ----------
    relevance
        (queries, depth) bool, in rank order.
    n_relevant
        (queries,) number R of relevant items in the collection for each query.
    k
        Cut-off.
    normalisation
        One of :data:`AP_NORMALISATIONS` (default ``"R"``, trec_eval ``map_cut_k``).

    Examples
    --------
    >>> rel, r = np.array([[1, 0, 1]], bool), np.array([4])
    >>> [round(float(average_precision_at_k(rel, r, 3, n)[0]), 4) for n in AP_NORMALISATIONS]
    [0.4167, 0.5556, 0.8333]
    """
    if normalisation not in AP_NORMALISATIONS:
        raise ParameterError(
            f"AP normalisation {normalisation!r}: expected one of {', '.join(AP_NORMALISATIONS)}"
        )
    rel = np.asarray(relevance, dtype=bool)[:, :k]
    ranks = np.arange(1, rel.shape[1] + 1)
    prec = np.cumsum(rel, axis=1) / ranks
    total = (prec * rel).sum(axis=1)
    r = np.asarray(n_relevant, dtype=np.float64)
    if normalisation == "min(k,R)":
        r = np.minimum(r, float(k))
    elif normalisation == "hits":
        r = rel.sum(axis=1).astype(np.float64)
    return np.divide(total, r, out=np.zeros_like(total), where=r > 0)

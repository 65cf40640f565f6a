"""Near-duplicate groups in an index: several images of one class and domain that are one picture.

PACS and UFU-DDD hold several sketches drawn from one source photo and
re-encoded copies of one painting; a query that finds its own near copy says
nothing about retrieval across domains. :func:`near_duplicate_groups` links two
images of the same label and domain when their descriptor distance is below
``ratio`` times the median distance between images of that domain, and
returns the connected components of those links.
"""

from __future__ import annotations

import numpy as np
from cgstore.formats.errors import ParameterError, StoreError

from .index import DISTRACTOR_LABEL

#: Descriptors used to find near-duplicates, first available wins.
DUPLICATE_DESCRIPTORS = ("gist", "nhog", "fhog", "spsift")


def _distances(x: np.ndarray, descriptor: str) -> np.ndarray:
    """(n, n) float64 distances: squared Euclidean (GIST), Canberra (HOG), 1 - intersection."""
    from .similarity import histogram_intersection, weighted_canberra, weighted_sq_euclidean

    x = np.asarray(x, dtype=np.float64)
    if descriptor == "spsift":
        return np.stack([1.0 - histogram_intersection(x[i], x) for i in range(len(x))])
    x = x.reshape(x.shape[0], x.shape[1], -1)
    dist = weighted_canberra if descriptor in ("nhog", "fhog") else weighted_sq_euclidean
    return np.stack([dist(x[i], x, None) for i in range(len(x))])


def near_duplicate_groups(
    arrays: dict[str, np.ndarray], *, ratio: float = 0.25, descriptor: str | None = None
) -> np.ndarray:
    """Group id of every image; images of one group are near-duplicates of each other.

    Parameters
    ----------
    arrays
        An index as :func:`retrieval.index.read_index` returns it.
    ratio
        Link threshold, relative to the median distance between images of the
        same domain (0 links nothing but exact copies).
    descriptor
        Descriptor the distances use (default: the first of
        :data:`DUPLICATE_DESCRIPTORS` the index holds).

    Returns
    -------
    numpy.ndarray
        (images,) int64; singletons get their own id, so ``len(set(groups))``
        is the number of distinct pictures.
    """
    if ratio < 0:
        raise ParameterError(f"near-duplicate ratio must be >= 0, got {ratio}")
    descriptor = descriptor or next((d for d in DUPLICATE_DESCRIPTORS if d in arrays), None)
    if descriptor is None or descriptor not in arrays:
        raise StoreError(f"the index holds no {descriptor or 'descriptor'} to compare images by")
    labels, domains = arrays["label"].astype(str), arrays["domain"].astype(str)
    parent = np.arange(len(labels))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for dom in sorted(set(domains)):
        idx = np.flatnonzero(domains == dom)
        if idx.size < 2:
            continue
        d = _distances(arrays[descriptor][idx], descriptor)
        off = d[~np.eye(idx.size, dtype=bool)]
        cut = ratio * float(np.median(off))
        lab = labels[idx]
        same = (lab[:, None] == lab[None, :]) & (lab[:, None] != DISTRACTOR_LABEL)
        for a, b in zip(*np.nonzero(np.triu(same & (d <= cut), 1)), strict=True):
            parent[root(idx[a])] = root(idx[b])
    roots = np.array([root(i) for i in range(len(labels))])
    return np.unique(roots, return_inverse=True)[1].astype(np.int64)

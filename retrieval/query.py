"""Querying an index with a new image, and contact sheets of the results (HTML or PNG)."""

from __future__ import annotations

import base64
import html
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from cgstore.formats.errors import FormatError, StoreError

from .describe import METRIC_OF, describe_image, query_weights, va_sp_sift
from .imageio import read_image, sha256_file, structure_problem
from .index import DEFAULT_GROUP
from .search import search_sharded, search_store


@dataclass
class QueryResult:
    """A ranked list: scores, indices, labels, domains and source paths, best first.

    ``structure`` is ``""`` for a query with structure, else why it has none
    (see :func:`retrieval.imageio.structure_problem`); ``is_self`` marks the
    results that are the query file itself (same SHA-256); ``excluded_self``
    counts those left out with ``exclude_self``.
    """

    query_path: str
    query_image: np.ndarray
    saliency: np.ndarray
    metric: str
    scores: np.ndarray
    indices: np.ndarray
    labels: list[str]
    domains: list[str]
    sources: list[str]
    is_self: list[bool] = field(default_factory=list)
    structure: str = ""
    excluded_self: int = 0


def query_image(
    store_path: str | os.PathLike,
    image_path: str | os.PathLike,
    *,
    descriptor: str = "nhog",
    va: bool = False,
    k: int = 10,
    threshold: float | None = None,
    group: str = DEFAULT_GROUP,
    scheduler: str | None = None,
    shards: int = 4,
    exclude_self: bool = False,
    strict: bool = False,
) -> QueryResult:
    """Describe ``image_path`` with the index's parameters and search the index.

    The search streams the stored descriptor block by block
    (:func:`retrieval.search.search_store`); with ``scheduler`` (a Dask
    distributed address) it runs as ``shards`` shards on that cluster
    (:func:`retrieval.search.search_sharded`).

    ``exclude_self`` leaves out indexed copies of the query file (same
    SHA-256); ``strict`` refuses (:class:`FormatError`) a query with no
    structure, which otherwise is answered with ``result.structure`` set.
    """
    import h5py
    from cgstore.formats import storage

    from .describe import Parameters

    grp = "/" + group.strip("/")
    with storage.open_store(store_path) as f:  # HDF5 or Zarr, path or URL
        if grp not in f:
            raise StoreError(f"{store_path}: no index group {grp!r}")
        g = f[grp]
        params = Parameters.from_json(g.attrs["parameters"])
        if descriptor not in g:
            raise StoreError(
                f"{store_path}:{grp}: holds no {descriptor!r} descriptor; it has "
                f"{', '.join(d for d in params.descriptors)}"
            )
        vocab = g["vocabulary"][...] if "vocabulary" in g else None

        def strings(name: str) -> np.ndarray:
            return np.asarray(
                g[name].asstr()[...] if h5py.check_string_dtype(g[name].dtype) else g[name][...]
            )

        labels, domains, sources = strings("label"), strings("domain"), strings("source")
        checksums = strings("checksum")
    img = read_image(image_path)
    problem = structure_problem(img)
    if problem and strict:
        raise FormatError(
            f"{image_path}: {problem} image, nothing to describe (refused in strict mode)"
        )
    digest = sha256_file(image_path)
    selves = np.flatnonzero(checksums.astype(str) == digest)
    k_asked = k
    if exclude_self:
        k = k + selves.size
    d = describe_image(img, params, vocab)
    weights = None
    if descriptor == "spsift":
        q = va_sp_sift(img, d["weights"], params, vocab) if va else d["spsift"]
    else:
        q = np.asarray(d[descriptor], dtype=np.float32)
        if descriptor == "gist":
            q = q.reshape(q.shape[0], -1)
        if va:
            weights = query_weights(d["weights"], descriptor, params, threshold)[None]
    if scheduler is None:
        res = search_store(
            store_path,
            grp,
            descriptor,
            q[None],
            metric=METRIC_OF[descriptor],
            k=k,
            weights=weights,
        )
    else:
        from distributed import Client

        with Client(scheduler) as client:
            res = search_sharded(
                Path(store_path).resolve(),
                grp,
                descriptor,
                q[None],
                metric=METRIC_OF[descriptor],
                k=k,
                weights=weights,
                n_shards=shards,
                client=client,
            )
    idx = res.indices[0]
    ok = idx >= 0
    if exclude_self:
        ok &= ~np.isin(idx, selves)
    scores = res.scores[0][ok][:k_asked]
    idx = idx[ok][:k_asked]
    return QueryResult(
        str(image_path),
        img,
        d["saliency"],
        res.metric,
        scores,
        idx,
        [str(labels[i]) for i in idx],
        [str(domains[i]) for i in idx],
        [str(sources[i]) for i in idx],
        [bool(np.isin(i, selves)) for i in idx],
        problem,
        int(selves.size) if exclude_self else 0,
    )


def _png_bytes(rgb: np.ndarray, side: int = 160) -> bytes:
    import cv2

    img = np.asarray(rgb)
    if img.dtype != np.uint8:
        img = np.clip(img * 255.0, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.applyColorMap(img, cv2.COLORMAP_INFERNO)[:, :, ::-1]
    scale = side / max(img.shape[:2])
    img = cv2.resize(
        img, (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale)))
    )
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
    return buf.tobytes()


def _result_images(result: QueryResult) -> list[np.ndarray | None]:
    out = []
    for src in result.sources:
        try:
            out.append(read_image(src))
        except Exception:  # noqa: BLE001 - a moved result file shows as a blank tile
            out.append(None)
    return out


def contact_sheet_html(result: QueryResult, path: str | os.PathLike) -> None:
    """Write a self-contained HTML page: query, its saliency map, then the ranked results."""
    from cgstore.formats.store import atomic_file

    def tile(png: bytes | None, caption: str) -> str:
        img = (
            f'<img src="data:image/png;base64,{base64.b64encode(png).decode()}">'
            if png is not None
            else '<div style="width:160px;height:160px;background:#ccc"></div>'
        )
        cap = html.escape(caption)
        return (
            f'<figure style="display:inline-block;margin:4px">{img}'
            f"<figcaption>{cap}</figcaption></figure>"
        )

    tiles = [
        tile(_png_bytes(result.query_image), "query"),
        tile(_png_bytes(result.saliency), "saliency"),
    ]
    for r, (img, s, lab, dom) in enumerate(
        zip(_result_images(result), result.scores, result.labels, result.domains, strict=True), 1
    ):
        tiles.append(tile(None if img is None else _png_bytes(img), f"{r}. {lab}/{dom} {s:.4g}"))
    body = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>cgstore query</title></head>"
        f"<body><h3>{html.escape(Path(result.query_path).name)} ({result.metric})</h3>"
        + "".join(tiles)
        + "</body></html>"
    )
    with atomic_file(path, overwrite=True) as tmp:
        Path(tmp).write_text(body, encoding="utf-8")


def contact_sheet_png(result: QueryResult, path: str | os.PathLike) -> None:
    """Write a PNG contact sheet (matplotlib): query, saliency, ranked results."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cgstore.formats.store import atomic_file

    imgs = [result.query_image, result.saliency, *_result_images(result)]
    caps = ["query", "saliency"] + [
        f"{r}. {lab}/{dom}"
        for r, (lab, dom) in enumerate(zip(result.labels, result.domains, strict=True), 1)
    ]
    cols = min(6, len(imgs))
    rows = -(-len(imgs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2 * cols, 2.2 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, img, cap in zip(axes.ravel(), imgs, caps, strict=False):
        if img is not None:
            ax.imshow(img, cmap="inferno" if np.ndim(img) == 2 else None)
        ax.set_title(cap, fontsize=7)
    fig.tight_layout()
    with atomic_file(path, overwrite=True) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)

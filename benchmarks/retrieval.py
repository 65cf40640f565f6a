"""Cross-domain retrieval with visual attention: the paper's protocol, indexing and query speed.

1. Protocol of de Melo et al. (sections 4-5) on a labelled image tree
   (default ``../shared/data/images/pacs_subset``, 4 domains x 7 classes):
   every image of a query domain queries the whole index (itself excluded);
   P@k and AP@k at k = 10, 30 for SP-SIFT, GIST, NHOG with and without visual
   attention (GBVS), one table per query domain in the shape of Tables 1-3,
   and the VA gain per domain. Optional distractor folders (``--distractors``).
2. Indexing throughput (images/s) of ``build_index`` with 2 worker processes.
3. Query latency (median, p95 over repeats) of one query at 1k, 10k, 100k
   indexed images (descriptors replicated from the real index with noise),
   for weighted Canberra NHOG (plain and VA), weighted Euclidean GIST and
   histogram intersection, beside FAISS ``IndexFlat(METRIC_Canberra)`` and
   ``IndexFlatIP`` in the same run (top-1 agreement with FAISS reported).
   Target: one weighted-Canberra NHOG query over 10k images < 50 ms on 2 cores.

    python benchmarks/retrieval.py            # full PACS subset, 400 words, 1k/10k/100k
    python benchmarks/retrieval.py --quick    # 3 images per class, 50 words, 1k/10k
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
from _report import RESULTS, markdown_table, save  # noqa: E402

# this script is called retrieval.py: keep its folder off sys.path so that
# ``import retrieval`` finds the package, not the script
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

PACS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "images" / "pacs_subset"
PAPER_METHODS = ("spsift", "va-spsift", "gist", "va-gist", "nhog", "va-nhog")


def subset_tree(src: Path, dst: Path, per_class: int) -> Path:
    """Symlink ``per_class`` images of every domain/class of ``src`` under ``dst``."""
    for dom in sorted(p for p in src.iterdir() if p.is_dir()):
        for cls in sorted(p for p in dom.iterdir() if p.is_dir()):
            (dst / dom.name / cls.name).mkdir(parents=True, exist_ok=True)
            for f in sorted(cls.iterdir())[:per_class]:
                (dst / dom.name / cls.name / f.name).symlink_to(f.resolve())
    return dst


def protocol(tree: Path, out: Path, args) -> dict:
    from retrieval.describe import Parameters
    from retrieval.evaluate import DISPLAY, evaluate_index
    from retrieval.index import build_index

    params = Parameters(
        descriptors=("spsift", "gist", "nhog"),
        saliency=args.saliency,
        words=args.words,
        vocab_images=args.vocab_images,
    )
    t0 = time.perf_counter()
    report = build_index(
        [tree],
        out,
        params=params,
        distractors=args.distractors,
        workers=args.workers,
        force=True,
        compression="none",
    )
    build_s = time.perf_counter() - t0
    ks = (10, 30)
    rows = evaluate_index(out, ks=ks, methods=PAPER_METHODS)
    tables = []
    for dom in dict.fromkeys(r.query_domain for r in rows):
        sub = [r for r in rows if r.query_domain == dom]
        table = [
            {
                "method": DISPLAY[r.method],
                "P@10": r.precision[10],
                "P@30": r.precision[30],
                "AP@10": r.average_precision[10],
                "AP@30": r.average_precision[30],
            }
            for r in sub
        ]
        tables.append((dom, sub[0].n_queries, table))
    gains = []
    for dom, _, table in tables:
        by = {t["method"]: t for t in table}
        for d in ("SP-SIFT", "GIST", "NHOG"):
            gains.append(
                {
                    "query domain": dom,
                    "descriptor": d,
                    "P@10 gain": by["VA-" + d]["P@10"] - by[d]["P@10"],
                    "P@30 gain": by["VA-" + d]["P@30"] - by[d]["P@30"],
                    "AP@10 gain": by["VA-" + d]["AP@10"] - by[d]["AP@10"],
                    "AP@30 gain": by["VA-" + d]["AP@30"] - by[d]["AP@30"],
                }
            )
    return {
        "images": report.indexed,
        "unreadable": report.failed,
        "build_seconds": build_s,
        "images_per_second": report.indexed / build_s,
        "workers": args.workers,
        "tables": [{"query_domain": d, "queries": n, "rows": t} for d, n, t in tables],
        "va_gain": gains,
    }


def _timeit(fn, repeats: int) -> tuple[float, float, float, object]:
    """Median and p95 wall time and median CPU time (all threads) in ms, and the last result."""
    out = fn()  # warm-up (numba compilation, caches)
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return (
        float(np.median(wall)) * 1e3,
        float(np.percentile(wall, 95)) * 1e3,
        float(np.median(cpu)) * 1e3,
        out,
    )


def _latency_at(n: int, base: dict, q: dict, w: dict, repeats: int, rng) -> list[dict]:
    """Latency rows of every method at ``n`` images (descriptors replicated with noise)."""
    import faiss

    from retrieval.search import search

    reps = -(-n // len(base["nhog"]))
    data = {}
    for k, v in base.items():
        x = np.tile(v, (reps,) + (1,) * (v.ndim - 1))[:n]
        x = x + rng.normal(0, 1e-3, x.shape).astype(np.float32) * (np.abs(x) > 0)
        data[k] = np.ascontiguousarray(x, dtype=np.float32)
    data["nhog16"] = data["nhog"].astype(np.float16)
    q = {**q, "nhog16": q["nhog"]}
    cases = {
        "NHOG canberra": dict(desc="nhog", metric="canberra", weights=None),
        "VA-NHOG canberra (T=0.3)": dict(desc="nhog", metric="canberra", weights=w["nhog"]),
        "NHOG canberra, float16 index": dict(desc="nhog16", metric="canberra", weights=None),
        "VA-NHOG canberra, float16 index": dict(
            desc="nhog16", metric="canberra", weights=w["nhog"]
        ),
        "VA-GIST sqeuclidean": dict(desc="gist", metric="sqeuclidean", weights=w["gist"]),
        "SP-SIFT intersection": dict(desc="spsift", metric="intersection", weights=None),
    }
    rows, ours = [], {}
    for name, c in cases.items():

        def run(c: dict = c) -> object:
            return search(
                q[c["desc"]],
                data[c["desc"]],
                metric=c["metric"],
                k=10,
                weights=c["weights"],
                block_images=4096,
            )

        med, p95, cpu, ours[name] = _timeit(run, repeats)
        rows.append(
            {
                "method": name,
                "images": n,
                "median_ms": med,
                "p95_ms": p95,
                "cpu_ms": cpu,
                "check": "",
            }
        )
    flat = data["nhog"].reshape(n, -1)
    canberra = faiss.IndexFlat(flat.shape[1], faiss.METRIC_Canberra)
    canberra.add(flat)
    med, p95, cpu, (_, ids) = _timeit(
        lambda: canberra.search(q["nhog"].reshape(1, -1), 10), repeats
    )
    mine = ours["NHOG canberra"].indices[0]
    overlap = len(set(ids[0].tolist()) & set(mine.tolist())) / 10
    check = f"top-1 equal: {ids[0, 0] == mine[0]}, top-10 overlap {overlap:.1f}"
    rows.append(
        {
            "method": "FAISS IndexFlat METRIC_Canberra (NHOG)",
            "images": n,
            "median_ms": med,
            "p95_ms": p95,
            "cpu_ms": cpu,
            "check": check,
        }
    )
    g = data["gist"].reshape(n, -1)
    ip = faiss.IndexFlatIP(g.shape[1])
    ip.add(g)
    med, p95, cpu_ip, _ = _timeit(lambda: ip.search(q["gist"].reshape(1, -1), 10), repeats)
    rows.append(
        {
            "method": "FAISS IndexFlatIP (GIST)",
            "images": n,
            "median_ms": med,
            "p95_ms": p95,
            "cpu_ms": cpu_ip,
            "check": "",
        }
    )
    return rows


def latency(index: Path, sizes: list[int], repeats: int, seed: int) -> list[dict]:
    """Query latency of our kernels and FAISS at each size."""
    import faiss

    from retrieval.describe import query_weights
    from retrieval.index import read_index

    faiss.omp_set_num_threads(2)
    params, a = read_index(index)
    rng = np.random.default_rng(seed)
    base = {
        "nhog": a["nhog"].astype(np.float32),
        "gist": a["gist"].reshape(len(a["gist"]), 64, -1).astype(np.float32),
        "spsift": a["spsift"].astype(np.float32),
    }
    q = {k: v[0] for k, v in base.items()}
    w = {d: query_weights(a["weights"][0], d, params)[None] for d in ("nhog", "gist")}
    rows = []
    for n in sizes:
        rows += _latency_at(n, base, q, w, repeats, rng)
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name in dict.fromkeys(r["method"] for r in rows):
        pts = [(r["images"], r["median_ms"]) for r in rows if r["method"] == name]
        ax.loglog(*zip(*pts, strict=True), marker="o", label=name)
    ax.axhline(50, color="grey", ls=":", label="50 ms target")
    ax.set_xlabel("indexed images")
    ax.set_ylabel("median query latency [ms]")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small subset, small vocabulary")
    ap.add_argument("--images", type=Path, default=PACS, help="domain/class/file image tree")
    ap.add_argument("--distractors", type=Path, nargs="*", default=[])
    ap.add_argument("--saliency", default="gbvs", choices=["gbvs", "spectral"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    args.words = 50 if args.quick else 400
    args.vocab_images = 40 if args.quick else 200
    sizes = [1_000, 10_000] if args.quick else [1_000, 10_000, 100_000]
    repeats = 5 if args.quick else 20
    with tempfile.TemporaryDirectory() as tmp:
        tree = subset_tree(args.images, Path(tmp) / "tree", 3) if args.quick else args.images
        out = Path(tmp) / "index.h5"
        proto = protocol(tree, out, args)
        lat = latency(out, sizes, repeats, args.seed)
    print(
        f"# Retrieval benchmark ({'quick' if args.quick else 'full'}), "
        f"{proto['images']} images, load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} CPUs\n"
    )
    print(
        f"Indexing: {proto['images_per_second']:.2f} images/s with {args.workers} workers "
        f"(GBVS + SP-SIFT + GIST + NHOG, {args.words}-word vocabulary, "
        f"{proto['build_seconds']:.1f} s)\n"
    )
    for t in proto["tables"]:
        print(f"## Queries: {t['query_domain']} ({t['queries']} images)\n")
        print(markdown_table(t["rows"], ["method", "P@10", "P@30", "AP@10", "AP@30"]) + "\n")
    print("## VA gain (VA minus plain)\n")
    print(
        markdown_table(
            proto["va_gain"],
            ["query domain", "descriptor", "P@10 gain", "P@30 gain", "AP@10 gain", "AP@30 gain"],
        )
        + "\n"
    )
    print(
        "## Query latency, one query, k = 10 (in memory; cpu_ms = CPU time of all threads, "
        "wall ~ cpu_ms / 2 on 2 free cores)\n"
    )
    print(markdown_table(lat, ["method", "images", "median_ms", "p95_ms", "cpu_ms", "check"]))
    name = "retrieval_quick" if args.quick else "retrieval"
    path = save(name, {"protocol": proto, "latency": lat, "quick": args.quick})
    plot(lat, RESULTS / f"{name}.png")
    print(f"\nwrote {path} and {RESULTS / (name + '.png')}")


if __name__ == "__main__":
    main()

"""Cross-domain retrieval with visual attention: the paper's protocol, indexing and query speed.

1. Protocol of de Melo et al. (sections 4-5) on a labelled image tree
   (default ``../shared/data/images/pacs_subset``, 4 domains x 7 classes):
   every image of a query domain queries the whole index (itself excluded);
   P@k and AP@k at k = 10, 30 for SP-SIFT, GIST, NHOG with and without visual
   attention (GBVS), one table per query domain in the shape of Tables 1-3
   with 95 % bootstrap intervals over queries, the VA gain per domain with
   paired randomisation and t-tests, and which AP@k divisor the paper's
   numbers fit. Optional distractor folders (``--distractors``).
   ``--faithfulness``: P@10 effect of each faithful choice (GBVS ``A.^1.5``
   and borders, LMgist's grey image, vl_hog's 25 x 25 grid) on the same images.
2. Indexing throughput (images/s) of ``build_index`` with 2 worker processes.
3. Query latency (median, p95 over repeats) of one query at 1k, 10k, 100k
   indexed images: real descriptors replicated with noise are streamed block
   by block into a real ``descriptors`` store (bounded memory), which is then
   searched (a) streamed block by block (``search_store``) and (b) read once
   into a :class:`retrieval.search.PackedIndex` (float32 and float16), for
   Canberra NHOG (plain and VA), weighted Euclidean VA-GIST and SP-SIFT
   intersection, beside FAISS ``IndexFlat(METRIC_Canberra)`` and ``IndexFlatIP``
   filled from the same store in the same run (top-1 agreement reported; one
   FAISS index in memory at a time; without the optional ``faiss`` those rows
   are skipped with a note). Target: one weighted-Canberra NHOG query over 10k
   images < 50 ms on 2 cores.

Every NHOG row reports wall and CPU time, the 1-minute load and its ratio to FAISS's
Canberra search at the same size; the VA rows' top-10 is checked against a float64 numpy
brute force (:func:`brute_force_canberra`, on the float16-rounded values for float16).
Summary rows go to ``benchmarks/RESULTS.md`` (``summarize.py``).

Measured (2026-12-25, under the benchmark lock, 2 cores shared with other jobs,
``--index`` of the quick subset, ``--nhog-only``; VA query with 50 % of the cells
active), load 2.3-3.5: 10k images, packed float32 36 ms wall / 22 ms CPU, float16
14 / 14 ms, FAISS Canberra 0.49 s; 100k images, float32 193 / 183 ms, float16 71 / 98 ms,
FAISS 4.9 s; at load 8.3-8.7, 10k: float32 22 / 22 ms, float16 28 / 14 ms, FAISS 2.2 s.
Against the previous kernels (numba ``parallel=True``, image-major cells), once in one
process at load 8 (not a row of this script): single-thread CPU 20-22 -> 16-17 ms
(float32) and 20-21 -> 10-12 ms (float16); two threads 26-29 -> 20-21 ms CPU (float32)
and 25-32 -> 12-15 ms (float16), the old CPU including OpenMP's spinning workers.

    python benchmarks/retrieval.py            # full PACS subset, 400 words, 1k/10k/100k
    python benchmarks/retrieval.py --quick    # 3 images per class, 50 words, 1k/10k
    python benchmarks/retrieval.py --quick --sizes 1000 --repeats 2   # smoke test
    python benchmarks/retrieval.py --index pacs.h5 --no-latency --faithfulness
    python benchmarks/retrieval.py --index pacs.h5 --sizes 10000 100000 --nhog-only --no-streamed
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
from _memory import peak_rss_mb  # noqa: E402
from _report import RESULTS, bench_lock, markdown_table, save  # noqa: E402
from _retrieval_protocol import evaluation_tables, faithfulness  # noqa: E402

# this script is called retrieval.py: keep its folder off sys.path so that
# ``import retrieval`` finds the package, not the script
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

PACS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "images" / "pacs_subset"


def subset_tree(src: Path, dst: Path, per_class: int) -> Path:
    """Symlink ``per_class`` images of every domain/class of ``src`` under ``dst``."""
    for dom in sorted(p for p in src.iterdir() if p.is_dir()):
        for cls in sorted(p for p in dom.iterdir() if p.is_dir()):
            (dst / dom.name / cls.name).mkdir(parents=True, exist_ok=True)
            for f in sorted(cls.iterdir())[:per_class]:
                (dst / dom.name / cls.name / f.name).symlink_to(f.resolve())
    return dst


def protocol(tree: Path, out: Path, args) -> dict:
    """Build the index and run :func:`retrieval.evaluate.evaluate`: means, intervals, VA tests."""
    from cgstore.retrieval.describe import Parameters
    from cgstore.retrieval.evaluate import DISPLAY, evaluate
    from cgstore.retrieval.index import build_index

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
    return {
        "images": report.indexed,
        "unreadable": report.failed,
        "build_seconds": build_s,
        "images_per_second": report.indexed / build_s,
        "workers": args.workers,
        **evaluation_tables(out, DISPLAY, evaluate, seed=args.seed),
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


def synthetic_store(path: Path, base: dict, n: int, seed: int, chunk: int = 2048) -> float:
    """Stream ``n`` synthetic images into a real ``descriptors`` store; returns seconds.

    Image ``i`` is real image ``i mod len(base)`` with uniform noise of +-1e-3 on
    its non-zero entries (a fresh generator per block), made block by block by dask,
    so memory stays one block whatever ``n`` (the store is written uncompressed).
    """
    import dask.array as da
    from cgstore.formats import store
    from cgstore.formats.schemas import descriptors as schema

    nbase = len(base["nhog"])

    def lazy(name: str) -> da.Array:
        v = base[name]

        def block(block_info=None) -> np.ndarray:
            (a, b), *_ = block_info[None]["array-location"]
            rng = np.random.default_rng([seed, a])
            x = v[np.arange(a, b) % nbase]
            noise = rng.random(x.shape, dtype=np.float32) - np.float32(0.5)
            return (x + np.float32(2e-3) * noise * (x != 0)).astype(np.float32)

        chunks = ((chunk,) * (n // chunk) + ((n % chunk,) if n % chunk else ()),)
        chunks += tuple((s,) for s in v.shape[1:])
        return da.map_blocks(block, chunks=chunks, dtype=np.float32, meta=np.empty((0,) * v.ndim))

    idx = np.arange(n) % nbase
    ds = schema.from_numpy(
        base["label"][idx],
        base["domain"][idx],
        [f"synthetic/{i}" for i in range(n)],
        ["0" * 64] * n,
        parameters={"synthetic": True, "seed": seed},
        nhog=lazy("nhog"),
        gist=lazy("gist"),
        spsift=lazy("spsift"),
    )
    t0 = time.perf_counter()
    store.write_dataset(
        path,
        "descriptors",
        ds,
        if_exists="replace_file",
        compression="none",
        chunks={"image": 1024},
    )
    return time.perf_counter() - t0


def _faiss_from_store(path: Path, variable: str, make):
    """A FAISS flat index ``make(dim)`` filled chunk by chunk from the store (float32 in RAM).

    The index's code buffer is sized once and written in place: ``add`` in
    chunks grows a ``std::vector`` by doubling, whose reallocations peak near
    3x the data (13 GiB at 100k NHOG instead of 6.5).
    """
    import faiss
    from cgstore.formats.blocks import iter_blocks, variable_info

    shape = variable_info(path, "descriptors", variable)["shape"]
    n, dim = shape[0], int(np.prod(shape[1:]))
    index = make(dim)
    index.codes.resize(n * dim * 4)
    codes = faiss.rev_swig_ptr(index.codes.data(), n * dim * 4).view(np.float32)
    codes = codes.reshape(n, dim)
    for b in iter_blocks(path, "descriptors", variable, "image", max_bytes=256 * 2**20):
        data = np.asarray(b.data, dtype=np.float32).reshape(-1, dim)
        codes[b.start : b.start + len(data)] = data
    index.ntotal = n
    return index


FAISS_NOTE = "faiss is not installed (optional: pip install -e '.[bench]')"


def _faiss():
    """The faiss module, or None when the optional peer is not installed."""
    try:
        import faiss
    except ImportError:
        return None
    return faiss


def brute_force_canberra(
    path: Path, q: np.ndarray, w: np.ndarray, k: int, dtype: str = "float32"
) -> np.ndarray:
    """Top-k image indices of the weighted Canberra distance in float64 numpy, block by block.

    The independent reference of the latency rows: no numba, no packing, the
    distance written as Eq. 2 (0/0 -> 0), ties by image index (stable sort),
    on the stored descriptors rounded to ``dtype`` (what a packed index holds).
    """
    from cgstore.formats.blocks import iter_blocks

    q64 = q.astype(np.float64)[None]
    scores = []
    for b in iter_blocks(path, "descriptors", "nhog", "image", max_bytes=8 * 2**20):
        x = np.asarray(b.data).astype(dtype).astype(np.float64)
        num, den = np.abs(q64 - x), np.abs(q64) + np.abs(x)
        term = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        scores.append(term.sum(-1) @ w[0])
    return np.argsort(np.concatenate(scores), kind="stable")[:k]


def _latency_at(
    n: int, path: Path, q: dict, w: dict, repeats: int, nhog_only: bool, streamed_rows: bool
) -> list[dict]:
    """Latency rows at ``n`` images of one synthetic store: streamed, packed, FAISS.

    Every NHOG row says whether its top-10 equals the float64 brute force
    (VA rows, :func:`brute_force_canberra`) or FAISS's (plain rows), and its
    ratio to FAISS's Canberra search in the same run.
    """
    import gc

    from cgstore.retrieval.search import PackedIndex, search_store

    faiss = _faiss()

    slow = max(3, repeats // 4) if n > 20_000 else repeats  # streamed and FAISS at 100k
    rows, ours = [], {}

    def row(method: str, layout: str, timing: tuple, check: str = "") -> dict:
        med, p95, cpu, _ = timing
        rows.append(
            {
                "method": method,
                "search": layout,
                "images": n,
                "median_ms": med,
                "p95_ms": p95,
                "cpu_ms": cpu,
                "load_1min": round(os.getloadavg()[0], 2),
                "check": check,
            }
        )
        print(
            f"  {n:>7} {method} [{layout}]: {med:.1f} ms median, {p95:.1f} p95, "
            f"{cpu:.1f} ms CPU, load {rows[-1]['load_1min']}",
            flush=True,
        )
        return rows[-1]

    va = "VA-NHOG canberra (T=0.3)"
    nhog_cases = {"NHOG canberra": None, va: w["nhog"]}
    reference = {
        dt: brute_force_canberra(path, q["nhog"], w["nhog"], 10, dt)
        for dt in ("float32", "float16")
    }

    def check(name: str, indices: np.ndarray, dtype: str = "float32") -> str:
        if name != va:
            return ""
        same = bool((indices[0] == reference[dtype]).all())
        return f"top-10 = float64 brute force{' on float16 values' * (dtype == 'float16')}: {same}"

    for name, wt in nhog_cases.items() if streamed_rows else ():

        def streamed(wt=wt) -> object:
            return search_store(
                path, "descriptors", "nhog", q["nhog"], metric="canberra", k=10, weights=wt
            )

        timing = _timeit(streamed, slow)
        row(name, "streamed from the store", timing, check(name, timing[3].indices))
    for dtype in ("float32", "float16"):
        t0 = time.perf_counter()
        packed = PackedIndex.from_store(path, "descriptors", "nhog", dtype=dtype)
        load_s = time.perf_counter() - t0
        for name, wt in nhog_cases.items():
            timing = _timeit(
                lambda p=packed, wt=wt: p.search(q["nhog"], metric="canberra", k=10, weights=wt),
                repeats,
            )
            ours[(name, dtype)] = row(
                name,
                f"in memory, packed {dtype} ({packed.nbytes / 2**30:.2f} GiB, "
                f"read in {load_s:.1f} s)",
                timing,
                check(name, timing[3].indices, dtype),
            )
            ours[(name, dtype)]["result"] = timing[3]
        del packed
        gc.collect()
    cases = (
        ()
        if nhog_only
        else (
            ("gist", "sqeuclidean", "VA-GIST sqeuclidean", w["gist"]),
            ("spsift", "intersection", "SP-SIFT intersection", None),
        )
    )
    for var, metric, method, wt in cases:
        packed = PackedIndex.from_store(path, "descriptors", var)
        row(
            method,
            "in memory, packed float32",
            _timeit(
                lambda p=packed, v=var, m=metric, wt=wt: p.search(q[v], metric=m, k=10, weights=wt),
                repeats,
            ),
        )
        del packed
        gc.collect()
    results = {key: r.pop("result") for key, r in ours.items()}
    if faiss is None:
        print(f"  {n:>7} FAISS rows skipped: {FAISS_NOTE}", flush=True)
        return rows
    canberra = _faiss_from_store(path, "nhog", lambda d: faiss.IndexFlat(d, faiss.METRIC_Canberra))
    timing = _timeit(partial(canberra.search, q["nhog"].reshape(1, -1), 10), slow)
    ids = timing[3][1]
    mine = results[("NHOG canberra", "float32")].indices[0]
    overlap = len(set(ids[0].tolist()) & set(mine.tolist())) / 10
    check_faiss = f"top-1 equal: {ids[0, 0] == mine[0]}, top-10 overlap {overlap:.1f}"
    peer = row("FAISS IndexFlat METRIC_Canberra (NHOG)", "in memory, float32", timing, check_faiss)
    for r in rows:
        if r["method"].startswith(("NHOG", "VA-NHOG")):
            r["ratio_to_faiss"] = r["median_ms"] / peer["median_ms"]
    del canberra
    gc.collect()
    if not nhog_only:
        ip = _faiss_from_store(path, "gist", faiss.IndexFlatIP)
        row(
            "FAISS IndexFlatIP (GIST)",
            "in memory, float32",
            _timeit(partial(ip.search, q["gist"].reshape(1, -1), 10), repeats),
        )
        del ip
        gc.collect()
    return rows


def latency(
    index: Path,
    tmp: Path,
    sizes: list[int],
    repeats: int,
    seed: int,
    nhog_only: bool = False,
    streamed_rows: bool = True,
) -> dict:
    """Query latency of cgstore's search and FAISS at each size, on synthetic stores."""
    from cgstore.retrieval.describe import query_weights
    from cgstore.retrieval.index import read_index

    faiss = _faiss()
    if faiss is not None:
        faiss.omp_set_num_threads(2)
    params, a = read_index(index)
    base = {
        "nhog": a["nhog"].astype(np.float32),
        "gist": a["gist"].astype(np.float32),
        "spsift": a["spsift"].astype(np.float32),
        "label": np.asarray(a["label"]),
        "domain": np.asarray(a["domain"]),
    }
    q = {
        "nhog": base["nhog"][0],
        "gist": base["gist"][0].reshape(64, -1),
        "spsift": base["spsift"][0],
    }
    w = {d: query_weights(a["weights"][0], d, params)[None] for d in ("nhog", "gist")}
    active = {d: float((w[d] != 0).mean()) for d in w}
    rows, stores = [], []
    for n in sizes:
        path = tmp / f"synthetic_{n}.h5"
        write_s = synthetic_store(path, base, n, seed)
        size = path.stat().st_size
        stores.append(
            {
                "images": n,
                "store_GiB": size / 2**30,
                "write_s": write_s,
                "write_MiB_per_s": size / 2**20 / write_s,
            }
        )
        print(f"  wrote {path.name}: {size / 2**30:.2f} GiB in {write_s:.1f} s", flush=True)
        rows += _latency_at(n, path, q, w, repeats, nhog_only, streamed_rows)
        path.unlink()
    return {
        "rows": rows,
        "stores": stores,
        "query_active_cells": active,
        "faiss": "present" if faiss is not None else f"rows skipped: {FAISS_NOTE}",
        "peak_rss_GiB": peak_rss_mb() / 1024.0,
    }


def summary_rows(lat: dict | None) -> list[dict]:
    """The headline rows for ``benchmarks/RESULTS.md``: NHOG queries beside FAISS, every size."""
    if not lat:
        return []
    peers = {
        r["images"]: r for r in lat["rows"] if r["method"].startswith("FAISS IndexFlat METRIC_")
    }
    out = []
    for r in lat["rows"]:
        if not r["method"].startswith(("NHOG", "VA-NHOG")) or "packed" not in r["search"]:
            continue
        peer = peers.get(r["images"])
        out.append(
            {
                "method": f"{r['method']}, {r['search'].split(' (')[0]}",
                "size": f"{r['images']} images",
                "peer": "FAISS IndexFlat METRIC_Canberra, unweighted" if peer else FAISS_NOTE,
                "wall_s": r["median_ms"] / 1e3,
                "peer_wall_s": peer["median_ms"] / 1e3 if peer else None,
                "cpu_s": r["cpu_ms"] / 1e3,
                "error": r["check"] or "-",
                "ratio": r.get("ratio_to_faiss"),
                "load": r["load_1min"],
            }
        )
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in dict.fromkeys((r["method"], r["search"].split(" (")[0]) for r in rows):
        pts = [
            (r["images"], r["median_ms"])
            for r in rows
            if (r["method"], r["search"].split(" (")[0]) == name
        ]
        ax.loglog(*zip(*pts, strict=True), marker="o", label=f"{name[0]} [{name[1]}]")
    ax.axhline(50, color="grey", ls=":", label="50 ms target")
    ax.set_xlabel("indexed images")
    ax.set_ylabel("median query latency [ms]")
    ax.legend(fontsize=5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(proto: dict, lat: dict | None, faith: list | None, args, load: tuple) -> str:
    """The markdown report: Tables 1-3 shape per query domain, VA tests, faithfulness, latency."""
    md = [
        f"# Retrieval benchmark ({'quick' if args.quick else 'full'}), {proto['images']} images",
        "",
        f"Machine: {os.cpu_count()} CPUs; load average (1, 5, 15 min) before: {load[0]}; "
        f"after: {load[1]}.",
        "",
    ]
    if proto.get("build_seconds"):
        md += [
            "## Indexing throughput",
            "",
            markdown_table(
                [
                    {
                        "images": proto["images"],
                        "workers": args.workers,
                        "seconds": proto["build_seconds"],
                        "images/s": proto["images_per_second"],
                        "pipeline": f"GBVS + SP-SIFT ({args.words} words) + GIST + NHOG",
                    }
                ],
                ["images", "workers", "seconds", "images/s", "pipeline"],
            ),
            "",
        ]
    st = proto["settings"]
    md.append(
        f"Means over queries with {st['confidence']:.0%} percentile bootstrap intervals "
        f"({st['n_resamples']} resamples, seed {st['seed']}); AP@k divided by "
        f"{st['ap_normalisation']}; ranked: {st['ranked']}.\n"
    )
    for t in proto["tables"]:
        md += [
            f"## Queries from {t['query_domain']} ({t['queries']} images)",
            "",
            markdown_table(t["rows"], ["method", "P@10", "P@30", "AP@10", "AP@30"]),
            "",
        ]
    md += [
        "## VA gain at P@10 per domain (VA minus plain, paired by query)",
        "",
        markdown_table(
            proto["va_gain"],
            ["query domain", "descriptor", "gain [95% CI]", "p randomisation", "p t-test"],
        ),
        "",
        "## Which AP@k divisor the paper's tables fit",
        "",
        markdown_table(proto["ap_fit"], list(proto["ap_fit"][0])),
        "",
    ]
    if faith:
        md += [
            "## Faithful choices: effect on P@10 (mean over query domains)",
            "",
            markdown_table(
                faith,
                [
                    "choice",
                    "paper",
                    "reference implementation",
                    "cgstore before",
                    "P@10 effect (default minus before)",
                ],
            ),
            "",
        ]
    if lat:
        md += [
            "## Synthetic stores (real descriptors replicated with noise, streamed in chunks)",
            "",
            markdown_table(lat["stores"], ["images", "store_GiB", "write_s", "write_MiB_per_s"]),
            "",
            "## Query latency, one query, k = 10",
            "",
            f"VA query: {lat['query_active_cells']['nhog']:.0%} of the NHOG cells and "
            f"{lat['query_active_cells']['gist']:.0%} of the GIST cells have non-zero weight. "
            "cpu_ms = CPU time of all threads (wall ~ cpu_ms / 2 on 2 free cores). "
            "Streamed: the store read block by block at every query (from the page cache). "
            f"Peak RSS {lat['peak_rss_GiB']:.2f} GiB. FAISS: {lat['faiss']}.",
            "",
            markdown_table(
                lat["rows"],
                [
                    "method",
                    "search",
                    "images",
                    "median_ms",
                    "p95_ms",
                    "cpu_ms",
                    "load_1min",
                    "ratio_to_faiss",
                    "check",
                ],
            ),
        ]
    return "\n".join(md) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small subset, small vocabulary")
    ap.add_argument("--images", type=Path, default=PACS, help="domain/class/file image tree")
    ap.add_argument("--index", type=Path, help="evaluate this built index instead of building")
    ap.add_argument("--distractors", type=Path, nargs="*", default=[])
    ap.add_argument("--saliency", default="gbvs", choices=["gbvs", "spectral"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sizes", type=int, nargs="*", help="indexed images of the latency rows")
    ap.add_argument("--repeats", type=int, help="timed queries per row (default 5, full: 20)")
    ap.add_argument("--no-latency", action="store_true", help="skip the query-latency part")
    ap.add_argument(
        "--faithfulness", action="store_true", help="measure each faithful choice's P@10 effect"
    )
    ap.add_argument("--tmp", type=Path, help="folder of the synthetic stores (default: $TMPDIR)")
    ap.add_argument(
        "--nhog-only", action="store_true", help="latency: only the NHOG rows and their FAISS peer"
    )
    ap.add_argument(
        "--no-streamed", action="store_true", help="latency: skip the rows streamed from the store"
    )
    args = ap.parse_args(argv)
    args.words = 50 if args.quick else 400
    args.vocab_images = 40 if args.quick else 200
    sizes = args.sizes or ([1_000, 10_000] if args.quick else [1_000, 10_000, 100_000])
    repeats = args.repeats or (5 if args.quick else 20)
    with bench_lock():  # one benchmark measures at a time on this machine
        _run(args, sizes, repeats)


def _run(args, sizes: list[int], repeats: int) -> None:
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    lat = faith = None
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        if args.index:
            from cgstore.retrieval.evaluate import DISPLAY, evaluate
            from cgstore.retrieval.index import read_index

            out = args.index
            proto = {
                "images": len(read_index(out)[1]["source"]),
                **evaluation_tables(out, DISPLAY, evaluate, seed=args.seed),
            }
        else:
            tree = subset_tree(args.images, Path(tmp) / "tree", 3) if args.quick else args.images
            out = Path(tmp) / "index.h5"
            proto = protocol(tree, out, args)
            print(f"indexed {proto['images']} images at {proto['images_per_second']:.2f}/s")
        if args.faithfulness:
            faith = faithfulness(out, Path(tmp), args.seed)
        if not args.no_latency:
            lat = latency(
                out, Path(tmp), sizes, repeats, args.seed, args.nhog_only, not args.no_streamed
            )
    load_after = " ".join(f"{x:.2f}" for x in os.getloadavg())
    md = report(proto, lat, faith, args, (load_before, load_after))
    print(md)
    name = "retrieval_quick" if args.quick else "retrieval"
    if args.sizes:  # a run at other sizes does not overwrite the default run's results
        name += "_" + "_".join(str(n) for n in sizes) + ("_nhog" if args.nhog_only else "")
    path = save(
        name,
        {
            "summary": summary_rows(lat),
            "protocol": proto,
            "latency": lat,
            "faithfulness": faith,
            "quick": args.quick,
        },
    )
    (RESULTS / f"{name}.md").write_text(md)
    if lat:
        plot(lat["rows"], RESULTS / f"{name}.png")
    print(f"\nwrote {path} and {RESULTS / (name + '.md')}")


if __name__ == "__main__":
    main()

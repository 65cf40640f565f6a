"""Truncated SVD of a stored BTF matrix: cgstore EM-PCA and merging against the usual tools.

On a generated BTF stored on disk (default: Dome I, 151 x 151 directions,
32 x 32 texels, one luminance channel: 22801 rows x 1024 texels float32, 93 MB,
a few minutes on 2 loaded cores; ``--size 128``: 22801 x 16384, ~1.5 GB, the
paper's scale, long; ``--quick``: UBO2003 81 x 81 directions, 32 x 32 texels,
6561 x 1024), for each rank k (default 64, 128, 200: the paper's ranks) it
measures CPU seconds (of the method's own child process) beside wall time, the
load average, peak RSS, passes over the data and relative error
``||B - U U^T B||_F / ||B||_F`` divided by the Eckart-Young optimum of:

- cgstore EM-PCA and merging with the **CLI defaults** (what ``cgstore btf
  compress`` does without options: EM-PCA 2 iterations, float32 block
  products; merging in Gram form, 40 extra components; both with the V pass
  the CLI makes, the other rows fit U only), and EM-PCA with the
  old defaults (``--tol 1e-4 --max-iter 30``, float64 products) for comparison,
- cgstore EM-PCA (range-finder pass + fixed EM iteration counts, float32 block
  products),
- cgstore eigenspace merging (Gram form, several block widths; the QR/SVD form),
- ``sklearn.utils.extmath.randomized_svd`` and
  ``sklearn.decomposition.IncrementalPCA`` (centred: its error includes the
  mean, i.e. it is a rank k+1 model; fed column blocks with ``partial_fit``),
- ``dask.array.linalg.svd_compressed`` with ``iterator="power"`` and ``"QR"``
  (``n_oversamples=10``, float32 data; each run checks its graph: ``2q + 2``
  products with the data and a float32 result, else the row is marked failed),
- the I/O floor (one read of the dataset) and one GEMM pass (``C^T B`` and
  ``B X^T`` for k columns, i.e. one streamed EM-PCA pass).

The optimum (``--reference``): ``svd`` is numpy's full SVD (default up to 4096
texels, where it takes seconds); ``krylov`` (default above, where a 22801 x 16384
float64 SVD or a full eigendecomposition of its 16384^2 Gram matrix takes far
too long on 2 cores) is a reference fit in its own child: cgstore EM-PCA with
float64 block products, 64 extra columns, a 3-iterate Rayleigh-Ritz window and
5 EM passes at the largest k (float64 and the wide oversampling because a
reference that misses energy makes every ratio against it look better), its
basis evaluated by an independent pass (``||B||^2 - ||U_k^T B||^2`` per prefix
k). Being a real basis, it can only overestimate the optimum error, so ratios
against it are never pessimistic; its own convergence (change over its last
pass) is reported, and ``--reference krylov,svd`` runs both (the first gives
the ratios) to check it where the SVD fits. Errors of every method are
evaluated the same way (``||B||^2 - ||Q^T B||^2`` with Q an orthonormal basis
of its U, float64).

EM-PCA keeps the decoded matrix in memory when it fits its budget
(``cache_bytes``, 512 MiB: the default and quick sizes do, the 1.5 GB file does
not and streams every pass); "EM-PCA streamed" rows force streaming. dask's
``svd_compressed`` likewise holds every chunk it read for the whole graph.

Every method runs in its own child process so that peak RSS is its own
(``rss_delta_mb`` = peak minus the RSS after imports, sampled every 5 ms;
``beyond_factors_mb`` subtracts U and V in float64, ``(n + m) k 8`` bytes). In-memory methods
(numpy, sklearn randomized) include loading the matrix in their time. The run
holds the machine's benchmark lock. Writes ``results/btf_compression_<tag>.json``,
``.md`` and ``.png`` (time vs error), ``<tag>`` naming the size or the data file
(``quick``, ``size32``, ``size128``, ``data-<file stem>``), so runs at different
sizes keep their own results.

    python benchmarks/btf_compression.py --quick
    python benchmarks/btf_compression.py            # 22801 x 1024, a few minutes
    python benchmarks/btf_compression.py --size 128 # ~1.5 GB file, long
    python benchmarks/btf_compression.py --data /work/bigstore/x.h5   # keep the input
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _memory import PeakRSS, peak_rss_mb, rss_mb  # noqa: E402
from _report import RESULTS, bench_lock, markdown_table, measured, save  # noqa: E402

GROUP = "btf/bench"
#: BLAS and dask threads per method (set by --threads; children read CGSTORE_BENCH_THREADS).
THREADS = int(os.environ.get("CGSTORE_BENCH_THREADS", "1"))


def make_data(path: Path, *, quick: bool, size: int | None, seed: int = 0) -> None:
    """Generate the stored benchmark BTF (luminance of a procedural stone) if missing."""
    from cgstore.btfstore import sampling
    from cgstore.btfstore.synthesis import generator
    from cgstore.formats import store
    from cgstore.formats.schemas import btf

    dirs = sampling.ubo2003() if quick else sampling.dome1()
    side = size or (32 if quick else 128)
    ds = generator.generated_btf("stone", dirs, dirs, size=side, seed=seed, rows_per_block=2)
    w = np.array([0.2126, 0.7152, 0.0722], np.float32)
    refl = ds.reflectance.data
    lum = (refl * w[None, None, :, None, None]).sum(axis=2, keepdims=True).astype(np.float32)
    one = btf.from_numpy(
        lum, dirs.theta, dirs.phi, dirs.theta, dirs.phi, channel=["Y"], sampling=dirs.name
    )
    chunks = generator.column_chunks(len(dirs), len(dirs), texels=min(16, side))
    store.write_dataset(
        path, GROUP, one, if_exists="replace_file", chunks=chunks, compression="none"
    )


# ----------------------------------------------------------------------------- child side


def _load(matrix: Any) -> np.ndarray:
    out = np.empty(matrix.shape, np.float32)
    for y0, y1 in matrix.block_ranges():
        c0, c1 = matrix.column_range(y0, y1)
        out[:, c0:c1] = matrix.read(y0, y1, dtype=np.float32)
    return out


def _energies(matrix: Any, Q: np.ndarray) -> tuple[np.ndarray, float]:
    """Captured energy ``||q_j^T B||^2`` per column of an orthonormal Q, and ``||B||_F^2``."""
    from cgstore.btfstore.factorize.empca import t_matmul

    e = np.zeros(Q.shape[1])
    total = 0.0
    Q32 = Q.astype(np.float32)
    for y0, y1 in matrix.block_ranges():
        B = matrix.read(y0, y1, dtype=np.float32)
        P = t_matmul(Q32, B)  # float32 product, squares summed in float64
        e += np.einsum("ij,ij->i", P, P, dtype=np.float64)
        total += float(np.einsum("ij,ij->", B, B, dtype=np.float64))
    return e, total


def _error_centred(matrix: Any, P: np.ndarray, mean: np.ndarray) -> float:
    r2 = b2 = 0.0
    for y0, y1 in matrix.block_ranges():
        B = matrix.read(y0, y1)
        C = B - mean[:, None]
        R = C - P @ (P.T @ C)
        r2 += float(np.sum(R * R))
        b2 += float(np.sum(B * B))
    return float(np.sqrt(r2 / b2))


def run_method(
    path: str, method: str, k: int, params: dict[str, Any], repeat: int = 1
) -> dict[str, Any]:
    """Run one method ``repeat`` times (in a child process); the fastest run is reported."""
    runs = [_run_once(path, method, k, params) for _ in range(max(1, repeat))]
    best = min(runs, key=lambda r: r["seconds"])
    best["rss_peak_mb"] = max(r["rss_peak_mb"] for r in runs)
    best["rss_delta_mb"] = max(r["rss_delta_mb"] for r in runs)
    best["runs"] = len(runs)
    return best


def _run_once(path: str, method: str, k: int, params: dict[str, Any]) -> dict[str, Any]:
    """One timed run of a method."""
    from cgstore.btfstore.factorize.empca import em_step, empca
    from cgstore.btfstore.factorize.matrix import BTFMatrix
    from cgstore.btfstore.factorize.merge import merged_svd

    rows = params.get("rows_per_block")
    matrix = BTFMatrix(path, GROUP, rows_per_block=rows)
    import gc

    gc.collect()
    base = rss_mb()
    sampler = PeakRSS().__enter__()
    timer = measured()
    clock = timer.__enter__()
    U = None
    passes: Any = 1
    extra: dict[str, Any] = {}
    if method == "io_floor":
        total = 0.0
        for y0, y1 in matrix.block_ranges():
            total += float(matrix.read(y0, y1, dtype=np.float32)[0, 0])
    elif method == "gemm_pass":
        C = np.linalg.qr(np.random.default_rng(0).standard_normal((matrix.shape[0], k)))[0]
        for y0, y1 in matrix.block_ranges():
            em_step(matrix, y0, y1, (C,), None, np.float32, False)
    elif method == "reference":
        res = empca(
            matrix,
            k,
            oversample=params.get("oversample", 64),
            window=3,
            max_iter=params.get("iterations", 5),
            tol=0.0,
            compute_dtype=params.get("dtype", "float64"),
            cache_bytes=4 * 2**30,
        )
        U, passes = None, res.passes
        extra["history"] = res.history
        ref_U = res.U
    elif method == "numpy_svd":
        B = _load(matrix).astype(np.float64)
        _, S, _ = np.linalg.svd(B, full_matrices=False)
        extra["singular_values"] = S.tolist()
    elif method == "empca":
        options = dict(params.get("options", {}))
        if not params.get("defaults"):
            options.setdefault("compute_dtype", "float32")
        res = empca(matrix, k, **options)
        U, passes = res.U, res.passes
        extra["iterations"] = res.iterations
    elif method == "merge":
        options = dict(params.get("options", {}))
        if not params.get("defaults"):
            options.setdefault("block_texels", params.get("block_texels"))
        res = merged_svd(matrix, k, **options)
        U, passes = res.U, res.passes
    elif method == "randomized_svd":
        from sklearn.utils.extmath import randomized_svd

        B = _load(matrix)
        U, _, _ = randomized_svd(B, k, n_iter=params["n_iter"], random_state=0)
        passes = "in memory"
    elif method == "ipca":
        from sklearn.decomposition import IncrementalPCA

        ipca = IncrementalPCA(n_components=k)
        passes = 1
        for y0, y1 in matrix.block_ranges():
            ipca.partial_fit(matrix.read(y0, y1, dtype=np.float32).T)
        P = ipca.components_.T.astype(np.float64)
        extra["dtype_out"] = str(ipca.components_.dtype)
    elif method in ("dask_power", "dask_qr"):
        import dask
        import dask.array as da
        import h5py

        f = h5py.File(path, "r")
        dset = f[GROUP]["reflectance"]
        nl, nv, nc, ny, nx = dset.shape
        A = da.from_array(dset, chunks=(nl, nv, nc, rows or 4, nx)).reshape(nl * nv * nc, ny * nx)
        q = params["n_power_iter"]
        u, s, v = da.linalg.svd_compressed(
            A,
            k,
            n_power_iter=q,
            n_oversamples=10,
            iterator="power" if method == "dask_power" else "QR",
            seed=0,
        )
        extra["dask_setup"] = _dask_setup(u, A, q)
        (U,) = dask.compute(u, scheduler="threads", num_workers=THREADS)
        extra["dask_setup"]["result_dtype"] = str(U.dtype)
        if extra["dask_setup"]["products"] != 2 * q + 2 or U.dtype != np.float32:
            raise RuntimeError(f"dask did not run the stated setup: {extra['dask_setup']}")
        U = np.asarray(U, dtype=np.float64)
        f.close()
        # dask keeps the chunks it read for the whole graph: one read, 2q+2 in-memory products
        passes = f"1 read, {2 * params['n_power_iter'] + 2} products"
    else:
        raise ValueError(method)
    timer.__exit__(None, None, None)
    seconds = clock.wall_s
    sampler.__exit__()
    peak = sampler.peak
    n, m = matrix.shape
    out = {
        "seconds": seconds,
        "cpu_s": clock.cpu_s,
        "load": f"{clock.load_start[0]:.1f}-{clock.load_end[0]:.1f}",
        "rss_peak_mb": peak,
        "rss_delta_mb": peak - base,
        "beyond_factors_mb": peak - base - (n + m) * k * 8 / 2**20,
        "maxrss_mb": peak_rss_mb(),
        "passes": passes,
    }
    if U is not None:
        Q = np.linalg.qr(np.asarray(U, dtype=np.float64))[0]  # an orthonormal basis of U
        e, total = _energies(matrix, Q)
        out["rel_error"] = float(np.sqrt(max(total - e.sum(), 0.0) / total))
    if method == "reference":
        e, total = _energies(matrix, ref_U)
        out["energies"], out["total"] = e.tolist(), total
    if method == "ipca":
        out["rel_error"] = _error_centred(matrix, P, ipca.mean_.astype(np.float64))
    out.update(extra)
    return out


def _dask_setup(u: Any, A: Any, q: int) -> dict[str, Any]:
    """What dask's graph does: products with the data ``A`` (direct or transposed), the dtypes.

    ``svd_compressed`` with ``n_power_iter=q`` multiplies by ``A`` or ``A^T``
    ``2 q + 2`` times (sketch, q round trips, the final projection).
    """
    deps = u.dask.dependencies
    transposed = {n for n, d in deps.items() if A.name in d and n.startswith("transpose")}
    products = sum(
        1
        for n, d in deps.items()
        if n.startswith(("tensordot", "dot", "matmul")) and (A.name in d or d & transposed)
    )
    return {
        "n_power_iter": q,
        "n_oversamples": 10,
        "data_dtype": str(A.dtype),
        "products": products,
    }


# ----------------------------------------------------------------------------- parent side


def _child(
    path: Path, method: str, k: int, params: dict[str, Any], repeat: int = 1
) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--child", json.dumps([str(path), method, k, params, repeat])]
    threads = str(THREADS)
    env = dict(
        os.environ,
        OMP_NUM_THREADS=threads,
        OPENBLAS_NUM_THREADS=threads,
        MKL_NUM_THREADS=threads,
        CGSTORE_BENCH_THREADS=threads,
    )
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=6 * 3600)
    if proc.returncode != 0:
        return {"failed": proc.stderr.strip().splitlines()[-1] if proc.stderr else "?"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _plan(
    ks: list[int], quick: bool, have_sklearn: bool, nx: int
) -> list[tuple[str, str, int, dict]]:
    """The methods per rank; at full size cut to fit ~35 minutes on a shared 2-core machine.

    Full size skips IncrementalPCA (one partial_fit SVD per 640-texel batch:
    ~6 min per k) and runs some variants only at some ranks: EM-PCA's tolerance
    run and 1 iteration at k <= 16, plain EM (window 1) at k = 64, a second merge
    block size at k <= 16, sklearn randomized_svd at k <= 64, dask's QR q=2 at
    k <= 64 and its power iterator at k <= 16.
    """
    plan: list[tuple[str, str, int, dict]] = [("I/O floor (one read)", "io_floor", 0, {})]
    for k in ks:
        small, mid = quick or k <= 16, quick or k <= 64
        plan.append((f"GEMM pass k={k} (float32)", "gemm_pass", k, {}))
        with_v = {"defaults": True, "options": {"compute_v": True}}  # as the CLI: V too
        plan.append(("cgstore EM-PCA CLI defaults (with V)", "empca", k, with_v))
        plan.append(("cgstore merge CLI defaults (with V)", "merge", k, with_v))
        old = {"tol": 1e-4, "max_iter": 30, "compute_dtype": "float64"}
        plan.append(
            ("cgstore EM-PCA old defaults (tol 1e-4, float64)", "empca", k, {"options": old})
        )
        plan.append(
            (
                "cgstore merge QR/SVD form (before Gram form)",
                "merge",
                k,
                {"options": {"form": "svd", "oversample": 10}, "block_texels": "auto"},
            )
        )
        for it in (1, 2, 3, 4) if quick else (1, 2, 3) if small else (2, 3):
            plan.append(
                (f"cgstore EM-PCA {it} it", "empca", k, {"options": {"max_iter": it, "tol": 0}})
            )
        if small:
            plan.append(("cgstore EM-PCA tol 1e-4", "empca", k, {"options": {"tol": 1e-4}}))
        if quick or k == 64:
            plan.append(
                (
                    "cgstore EM-PCA 2 it, plain EM (window 1)",
                    "empca",
                    k,
                    {"options": {"max_iter": 2, "tol": 0, "window": 1}},
                )
            )
        if quick:
            plan.append(
                (
                    "cgstore EM-PCA tol 1e-4 streamed",
                    "empca",
                    k,
                    {"options": {"tol": 1e-4, "cache_bytes": 0}},
                )
            )
        from cgstore.btfstore.factorize.merge import DEFAULT_OVERSAMPLE

        auto_rows = max(1, -(-2 * (k + DEFAULT_OVERSAMPLE) // nx))
        plan.append(
            (
                f"cgstore merge auto ({auto_rows * nx} texels/block)",
                "merge",
                k,
                {"block_texels": "auto"},
            )
        )
        for rows in (1, 4) if quick else (2 * auto_rows,) if small else ():
            if rows != auto_rows:
                plan.append(
                    (
                        f"cgstore merge {rows * nx} texels/block",
                        "merge",
                        k,
                        {"rows_per_block": rows, "block_texels": None},
                    )
                )
        if have_sklearn and mid:
            plan.append(("sklearn randomized_svd n_iter=4", "randomized_svd", k, {"n_iter": 4}))
        if have_sklearn and quick:
            plan.append(("sklearn IncrementalPCA (centred)", "ipca", k, {}))
        for qi in (1, 2, 4) if mid else (1, 4):
            plan.append((f"dask svd_compressed QR q={qi}", "dask_qr", k, {"n_power_iter": qi}))
        for qi in (1, 4) if quick else (4,) if small else ():
            plan.append(
                (f"dask svd_compressed power q={qi}", "dask_power", k, {"n_power_iter": qi})
            )
    return plan


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small size (6561 x 1024)")
    parser.add_argument(
        "--size", type=int, default=None, help="texels per side (default 32; 128: ~1.5 GB)"
    )
    parser.add_argument("--ks", default=None, help="ranks (default 64,128,200; quick: 16,64)")
    parser.add_argument("--data", default=None, help="stored BTF to use/create")
    parser.add_argument(
        "--repeat", type=int, default=None, help="runs per method, fastest kept (quick: 3)"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="BLAS/dask threads per method (default: 1 with --quick, else all cores); "
        "OpenBLAS with 2 threads on a loaded 2-core machine is ~4x slower than 1",
    )
    parser.add_argument(
        "--reference",
        default=None,
        help="optimum: svd (numpy full SVD), krylov (float64 reference fit), or both "
        "comma-separated, the first gives the ratios (default: svd with --quick, else krylov)",
    )
    parser.add_argument("--plot-only", default=None, help="redraw the PNG of a results JSON")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.plot_only:
        payload = json.loads(Path(args.plot_only).read_text())
        _plot(payload["rows"], payload["ks"], Path(args.plot_only).with_suffix(".png"))
        return 0
    if args.child:
        path, method, k, params, repeat = json.loads(args.child)
        print(json.dumps(run_method(path, method, k, params, repeat)))
        return 0

    load_start = os.getloadavg()
    repeat = args.repeat or (3 if args.quick else 1)
    global THREADS
    THREADS = args.threads or (1 if args.quick else (os.cpu_count() or 1))
    ks = [int(v) for v in (args.ks or ("16,64" if args.quick else "64,128,200")).split(",")]
    RESULTS.mkdir(parents=True, exist_ok=True)
    size = args.size or 32
    tag = output_tag(args.quick, size, args.data)
    path = Path(args.data or RESULTS / f"btf_compression_{tag}.h5")
    if not path.exists():
        t0 = time.perf_counter()
        make_data(path, quick=args.quick, size=size)
        print(f"generated {path} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    with bench_lock():
        return _measure(args, path, tag, ks, repeat, load_start)


def output_tag(quick: bool, size: int | None, data: str | None) -> str:
    """Name of a run's outputs: the data file's stem, else the size (runs never overwrite others).

    Examples
    --------
    >>> output_tag(False, 128, None), output_tag(True, None, None), output_tag(False, 32, "/x/a.h5")
    ('size128', 'quick', 'data-a')
    """
    if data:
        return "data-" + Path(data).stem
    if quick:
        return "quick" if size in (None, 32) else f"quick{size}"
    return f"size{size or 32}"


def _measure(args: Any, path: Path, tag: str, ks: list[int], repeat: int, load_start) -> int:
    try:
        import sklearn  # noqa: F401

        have_sklearn = True
    except ImportError:
        have_sklearn = False
    from cgstore.btfstore.factorize.matrix import BTFMatrix

    n, m = BTFMatrix(str(path), GROUP).shape
    print(f"matrix {n} x {m} float32, {n * m * 4 / 1e6:.0f} MB on disk", file=sys.stderr)
    rows: list[dict[str, Any]] = []
    optima: dict[str, np.ndarray] = {}
    refs = (args.reference or ("svd" if args.quick or m <= 4096 else "krylov")).split(",")
    for ref in refs:
        if ref == "svd":
            full = _child(path, "numpy_svd", 0, {})
            S = np.asarray(full.pop("singular_values"))
            energy = S**2
            total = float(np.sum(energy))
            rows.append({"method": "numpy full SVD (optimum)", "k": "all", **full})
        elif ref == "krylov":
            full = _child(path, "reference", max(ks), {})
            energy, total = np.asarray(full.pop("energies")), float(full.pop("total"))
            hist = full.pop("history")
            full["reference_last_change"] = (hist[-2] - hist[-1]) / hist[-1]
            full["reference_history"] = hist
            rows.append({"method": "float64 reference fit (optimum)", "k": max(ks), **full})
        else:
            raise SystemExit(f"unknown reference {ref!r}")
        cum = np.concatenate([[0.0], np.cumsum(energy)])
        optima[ref] = np.sqrt(np.maximum(total - cum, 0.0) / total)
        print(f"reference {ref}: {rows[-1]}", file=sys.stderr)
    opt_of = optima[refs[0]]
    if len(refs) > 1:
        for k in ks:
            rows.append(
                {
                    "method": f"check: {refs[1]} / {refs[0]} optimum",
                    "k": k,
                    "ratio": f"{optima[refs[1]][k] / opt_of[k]:.6f}",
                }
            )
    nx = BTFMatrix(str(path), GROUP).shape5[4]
    for label, method, k, params in _plan(ks, args.quick, have_sklearn, nx):
        r = _child(path, method, k, params, repeat)
        row = {"method": label, "k": k or "-", **r}
        if "rel_error" in r and k:
            opt = float(opt_of[k])
            row["optimum"] = opt
            row["error/optimum"] = r["rel_error"] / opt if opt > 0 else float("nan")
            row["ratio"] = f"{row['error/optimum']:.4f}"
        rows.append(row)
        print(f"{label:40s} k={k:<4} {r}", file=sys.stderr, flush=True)
    columns = [
        "method",
        "k",
        "cpu_s",
        "seconds",
        "load",
        "passes",
        "rss_delta_mb",
        "beyond_factors_mb",
        "rel_error",
        "ratio",
    ]
    table = markdown_table(rows, columns)
    print(table)
    payload = {
        "matrix": [n, m],
        "data": str(path),
        "ks": ks,
        "threads": THREADS,
        "repeat": repeat,
        "reference": refs[0],
        "load_average_start": load_start,
        "load_average": os.getloadavg(),
        "rows": rows,
    }
    json_path = save(f"btf_compression_{tag}", payload)
    print(f"load average {load_start} at the start, {os.getloadavg()} at the end", file=sys.stderr)
    (RESULTS / f"btf_compression_{tag}.md").write_text(table + "\n")
    _plot(rows, ks, RESULTS / f"btf_compression_{tag}.png")
    print(f"wrote {json_path}", file=sys.stderr)
    return 0


_MARKERS = {"cgstore EM-PCA": "o", "cgstore merge": "s", "sklearn": "^", "dask": "x"}


def _plot(rows: list[dict[str, Any]], ks: list[int], png: Path) -> None:
    """Time against excess error (error / optimum - 1) per rank, one marker per family."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ks), figsize=(6.5 * len(ks), 4.8), squeeze=False)
    for ax, k in zip(axes[0], ks, strict=True):
        for r in rows:
            if r.get("k") != k or "error/optimum" not in r or "seconds" not in r:
                continue
            marker = next((m for f, m in _MARKERS.items() if r["method"].startswith(f)), "+")
            excess = max(r["error/optimum"] - 1.0, 1e-6)
            ax.scatter(r["seconds"], excess, marker=marker, s=40, label=r["method"])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel("relative error / Eckart-Young optimum - 1 (floor 1e-6)")
        ax.set_title(f"k = {k}")
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())

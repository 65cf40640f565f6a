"""Sparse BTF reconstruction (den Brok et al.): their Tables 1 and 2 in shape, figures, GEMM time.

On a generated database (``classes x per_class`` procedural materials, the
last of each class held out for testing) it fits per-cluster ABRDF (p = 1)
and ABTF (p x p) bases by per-material fits merged per cluster, and reports
in the log Y channel:

- **Table 1**: relative projection error of each test material on its
  cluster's basis for 128 ... 2048 basis ABRDFs and 1024 / 2048 ABTFs (capped
  by what the data supports, the actual rank is printed), with the FMF
  reference (the test material's own 128 eigen-ABRDFs), and rows "(global)":
  the same ABRDF columns on the global model (every cluster's ABRDF basis
  merged, sec. 4.1.1; ``cgstore btf merge-basis``);
- **Table 2**: relative reconstruction error from ``n_s`` samples (the pmap7
  count) with the pmap7 baseline, random samples and Algorithm 1
  ("optimised"), for ABRDF (``k = 0.75 n_s``, as the paper's 1024 of 1369)
  and ABTF (``k = 1.5 n_s``, as 2048) models, next to the projection error
  at that rank (the lower bound); "optimised max" is Algorithm 1 on the worst
  channel's kappa (``plan --condition max``), and kappa(M U) of every plan is
  reported per channel (log Y, U/Y, V/Y);
- run time and peak RSS of fitting, planning and reconstruction;
- the performance target: reconstruction time against one GEMM of the same
  shapes (``U @ C``), ABRDF- and ABTF-wise, on synthetic data of the given
  shape (``--perf-*``; the issue's target is 151 x 151 directions, 256 x 256
  texels, 1369 samples, 2048 vectors).

Figures (``results/``): error against sample count (optimised vs random,
ABRDF vs ABTF), planning time against reconstruction error over the step
budget of Algorithm 1, and the paper's Figure 4 (ground truth,
reconstructions, 20x absolute difference) for one (light, view) pair.

    python benchmarks/btf_sparse.py --quick     # CI scale, a few minutes
    python benchmarks/btf_sparse.py             # Dome I, 32 x 32 texels, long
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _memory import PeakRSS  # noqa: E402
from _report import RESULTS, bench_lock, markdown_table, measured, save  # noqa: E402

NAME = "btf_sparse"


def _cpu_seconds() -> float:
    """CPU seconds of this process and its children so far."""
    me, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _pct(x: float | None) -> str | float:
    return "—" if x is None else round(100.0 * x, 2)


# --------------------------------------------------------------------------- experiment

#: Block products of the error passes (the solve and every sum stay float64): float32 halves
#: their time and changes the reported errors by ~1e-6 of their value.
DTYPE = np.float32
_PROJ: dict[tuple, float] = {}


def projection_error(model, entry, rank: int | None = None) -> float:
    """Projection error of a test material on a model's first ``rank`` vectors (memoised).

    Table 1 asks for 1024 and 2048 ABTFs and Table 2 for 1.5 n_s; when the
    data caps all of them at one rank, the error pass runs once.
    """
    from cgstore.btfstore.sparse.accuracy import model_projection_error

    k = min(int(rank or model.ranks[0]), model.ranks[0])
    key = (model.cluster, model.patch_size, model.fit_stride, entry.path, entry.group, k)
    if key not in _PROJ:
        _PROJ[key] = model_projection_error(model, entry.path, entry.group, rank=k, dtype=DTYPE)
    return _PROJ[key]


def table1_row(cls, entry, abrdf, abtf, ranks, abtf_ranks, fmf_rank) -> dict[str, Any]:
    from cgstore.btfstore.factorize.matrix import BTFMatrix
    from cgstore.btfstore.factorize.merge import fit_model

    row: dict[str, Any] = {"class": cls}
    B = BTFMatrix(entry.path, entry.group, channels=(0,), color_model=abrdf.color_model)
    data = B.read(0, B.shape5[3])
    own = fit_model(data, fmf_rank)
    row["FMF"] = _pct(np.linalg.norm(data - own.U @ (own.U.T @ data)) / np.linalg.norm(data))
    for k in ranks:
        ok = k <= abrdf.ranks[0]
        row[f"ABRDF {k}"] = _pct(projection_error(abrdf, entry, k) if ok else None)
    row["ABRDF max rank"] = abrdf.ranks[0]
    row["ABRDF max"] = _pct(projection_error(abrdf, entry))
    for k in abtf_ranks:
        kk = min(k, abtf.ranks[0])
        row[f"ABTF {k}"] = _pct(projection_error(abtf, entry, kk))
        row[f"ABTF {k} rank"] = kk
    return row


def table1_global_row(cls, entry, glob, ranks) -> dict[str, Any]:
    """Table 1's ABRDF columns on the global model (every cluster merged; paper sec. 4.1.1)."""
    row: dict[str, Any] = {"class": f"{cls} (global)"}
    for k in ranks:
        ok = k <= glob.ranks[0]
        row[f"ABRDF {k}"] = _pct(projection_error(glob, entry, k) if ok else None)
    row["ABRDF max rank"] = glob.ranks[0]
    row["ABRDF max"] = _pct(projection_error(glob, entry))
    return row


def table2_row(cls, entry, models, ns, steps, seed, timings) -> tuple[dict[str, Any], dict]:
    from cgstore.btfstore.sparse.accuracy import reconstruction_error
    from cgstore.btfstore.sparse.sampling_plans import plan_for_model, random_plan

    row: dict[str, Any] = {"class": cls, "samples": ns}
    plans: dict[str, Any] = {}
    for label, model, frac in (("ABRDF", models[0], 0.75), ("ABTF", models[1], 1.5)):
        k = int(min(model.ranks[0], max(1, frac * ns)))
        m = model.truncated(k)
        row[f"{label} k"] = k
        row[f"{label} proj"] = _pct(projection_error(model, entry, k))
        pm = plan_for_model(m, device="pmap7")
        rnd = random_plan(pm.n_samples, n_light=m.n_light, n_view=m.n_view, seed=seed)
        with PeakRSS() as ph:
            opt = plan_for_model(m, pm.n_samples, device="free", steps=steps, seed=seed)
        timings.append(
            {
                "class": cls,
                "model": label,
                "phase": "plan (Algorithm 1)",
                "s": ph.seconds,
                "peak MB": ph.peak,
                "note": f"{opt.report.steps} steps, {opt.report.kappa_method}",
            }
        )
        opt_pm = plan_for_model(m, pm.n_samples, steps=steps, seed=seed, init=pm)
        # the joint system: Algorithm 1 on the worst channel's kappa (plan --condition max)
        opt_max = plan_for_model(m, pm.n_samples, steps=steps, seed=seed, condition="max")
        for name, plan in (
            ("pmap7", pm),
            ("random", rnd),
            ("optimised", opt),
            ("optimised from pmap7", opt_pm),
            ("optimised max", opt_max),
        ):
            from cgstore.btfstore.sparse.sampling_plans import model_kappa

            plan.kappa = model_kappa(m, plan)
            try:
                with PeakRSS() as ph:
                    err = reconstruction_error(m, entry.path, entry.group, plan=plan, dtype=DTYPE)
                row[f"{label} {name}"] = _pct(err)
                if name == "optimised":
                    timings.append(
                        {
                            "class": cls,
                            "model": label,
                            "phase": "reconstruct (error pass)",
                            "s": ph.seconds,
                            "peak MB": ph.peak,
                            "note": f"{plan.n_samples} samples",
                        }
                    )
            except Exception as exc:  # noqa: BLE001 - a rank-deficient plan is a result here
                row[f"{label} {name}"] = f"fails ({type(exc).__name__})"
            row[f"{label} {name} kappa"] = plan.kappa[0]
            for channel, kappa in zip(m.channels, plan.kappa, strict=True):
                row[f"{label} {name} kappa {channel}"] = kappa
        plans[label] = (m, pm, opt, rnd)
    return row, plans


def gemm_comparison(n_dir, k, ns, ny, nx, p, block_rows, seed) -> dict[str, Any]:
    """Reconstruction time vs one GEMM ``U @ C`` of the same shapes (float32, one channel)."""
    from cgstore.btfstore.sparse.patches import PatchGrid, halo_rows
    from cgstore.btfstore.sparse.reconstruct import Reconstructor
    from cgstore.btfstore.sparse.sampling_plans import measured_rows

    rng = np.random.default_rng(seed)
    rows = n_dir * p * p
    # a Gaussian basis scaled to unit-norm columns (kappa ~1.2 at these shapes): the timing of
    # the products does not depend on exact orthonormality, and this needs no QR of 1.7 GB
    U = rng.standard_normal((rows, k), dtype=np.float32)
    U *= np.float32(1.0 / np.sqrt(rows))
    dirs = np.sort(rng.choice(n_dir, ns, replace=False))
    MU = measured_rows(U, dirs, p).astype(np.float64)
    P = np.linalg.pinv(MU).astype(np.float32)
    recon = Reconstructor([U], [P], p, n_dir, 1, [float("nan")], [k], None)
    _ = U @ rng.standard_normal((k, 64)).astype(np.float32)  # warm up BLAS
    t_rec = t_gemm = 0.0
    flops_gemm = 0.0
    for y0 in range(0, ny, block_rows):
        y1 = min(ny, y0 + block_rows)
        a, b = halo_rows(y0, y1, ny, p) if p > 1 else (y0, y1)
        images = rng.standard_normal((ns, 1, b - a, nx)).astype(np.float32)
        t0 = time.perf_counter()
        out = recon.coded_block(images, rows=(y0 - a, y1 - a))
        t_rec += time.perf_counter() - t0
        m = PatchGrid(b - a, nx, p, 1).count if p > 1 else (b - a) * nx
        C = rng.standard_normal((k, m)).astype(np.float32)
        t0 = time.perf_counter()
        X = U @ C
        t_gemm += time.perf_counter() - t0
        flops_gemm += 2.0 * rows * k * m
        del out, X
    # the blocked GEMMs include the patches of every block's halo rows; the GEMM of the whole
    # image's shape (every patch once) is timed at the same rate
    whole = PatchGrid(ny, nx, p, 1).count if p > 1 else ny * nx
    t_whole = t_gemm * (2.0 * rows * k * whole) / flops_gemm if flops_gemm else float("nan")
    return {
        "model": "ABTF" if p > 1 else "ABRDF",
        "shape": f"{n_dir} dirs x {ny}x{nx} texels, {ns} samples, k={k}, p={p}",
        "reconstruct s": t_rec,
        "GEMM s": t_gemm,
        "ratio": t_rec / t_gemm if t_gemm > 0 else float("nan"),
        "GEMM GFLOP": flops_gemm / 1e9,
        "whole-image GEMM s": t_whole,
        "ratio to whole-image GEMM": t_rec / t_whole if t_whole > 0 else float("nan"),
        "target ratio": 2.0,
    }


def kappa_methods(label, model, ns, steps, seed) -> list[dict[str, Any]]:
    """Algorithm 1 with each kappa tracker on the same basis and seed: time, swaps kept, kappa."""
    from cgstore.btfstore.sparse.sampling_plans import plan_for_model

    rows = []
    for method in ("dense", "woodbury", "spectral"):
        with PeakRSS() as ph:
            plan = plan_for_model(model, ns, steps=steps, seed=seed, kappa_method=method)
        r = plan.report
        rows.append(
            {
                "model": label,
                "k": model.ranks[0],
                "method": r.kappa_method,
                "steps": r.steps,
                "ms / step": 1e3 * ph.seconds / max(r.steps, 1),
                "accepted": r.accepted,
                "final kappa": r.final_kappa,
            }
        )
    base = rows[0]["ms / step"]
    for row in rows:
        row["speed-up vs dense"] = base / row["ms / step"]
    return rows


#: The real Dome I angle table (``../shared/data`` next to the checkout).
REAL_SAMPLING = Path(__file__).resolve().parents[2] / "shared/data/btf/bonn_dome1_angles.bin"


def real_sampling_conditioning(table, workdir, size, ranks_m, steps, seed) -> list[dict[str, Any]]:
    """kappa per channel of dome plans (whole lights) on the real Dome I angle table.

    Three generated leather materials on the 151 measured directions of the
    table, one ABRDF cluster basis (k = 0.75 x 1369 capped by the data),
    1369 samples rounded up to whole lights; Algorithm 1 on log Y (the
    paper's one-basis kappa) and on the worst channel (``--condition max``).
    """
    from cgstore.btfstore.sampling import load_bonn_angles
    from cgstore.btfstore.sparse.linear_models import fit_cluster
    from cgstore.btfstore.sparse.sampling_plans import plan_for_model
    from cgstore.btfstore.synthesis.database import generate_database

    dirs = load_bonn_angles(table)
    db = generate_database(
        workdir / "real_dome1.h5", ["leather"], 3, dirs, dirs, size=size, seed=seed,
        overwrite=True, compression="none",
    )  # fmt: skip
    model = fit_cluster(db.entries, rank=2048, material_ranks=ranks_m)
    k = int(min(model.ranks[0], 0.75 * 1369))
    m = model.truncated(k)
    rows = []
    for condition in ("logY", "max"):
        with PeakRSS() as ph:
            plan = plan_for_model(
                m, 1369, device="dome", condition=condition, steps=steps, seed=seed
            )
        row: dict[str, Any] = {
            "condition": condition,
            "unit": plan.unit,
            "lights": plan.shots,
            "samples": plan.n_samples,
            "k": m.ranks,
            "plan s": ph.seconds,
        }
        for channel, kappa in zip(m.channels, plan.kappa, strict=True):
            row[f"kappa {channel}"] = kappa
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- figures


def figure_samples(entry, models, counts, steps, seed) -> dict[str, Any]:
    """Reconstruction error against sample count (optimised and random, ABRDF and ABTF)."""
    from cgstore.btfstore.sparse.accuracy import reconstruction_error
    from cgstore.btfstore.sparse.sampling_plans import minimum_samples, plan_for_model, random_plan

    out: dict[str, Any] = {}
    for label, model, frac in (("ABRDF", models[0], 0.75), ("ABTF", models[1], 1.5)):
        k = int(min(model.ranks[0], max(1, frac * min(counts))))
        m = model.truncated(k)
        for ns in counts:
            if ns < minimum_samples(k, m.patch_size):
                continue
            for name in ("optimised", "random"):
                plan = (
                    plan_for_model(m, ns, steps=steps, seed=seed)
                    if name == "optimised"
                    else random_plan(ns, n_light=m.n_light, n_view=m.n_view, seed=seed)
                )
                try:
                    err = reconstruction_error(m, entry.path, entry.group, plan=plan, dtype=DTYPE)
                except Exception:  # noqa: BLE001
                    err = float("nan")
                out.setdefault(f"{label} {name} (k={k})", []).append((ns, err))
    return out


def figure_budget(entry, model, ns, budgets, seed) -> list[dict[str, Any]]:
    """Planning time against reconstruction error over the step budget of Algorithm 1."""
    from cgstore.btfstore.sparse.accuracy import reconstruction_error
    from cgstore.btfstore.sparse.sampling_plans import plan_for_model, random_plan

    rows = []
    for b in budgets:
        t0 = time.perf_counter()
        plan = (
            plan_for_model(model, ns, steps=b, seed=seed)
            if b
            else random_plan(ns, n_light=model.n_light, n_view=model.n_view, seed=seed)
        )
        seconds = time.perf_counter() - t0
        try:
            err = reconstruction_error(model, entry.path, entry.group, plan=plan, dtype=DTYPE)
        except Exception:  # noqa: BLE001
            err = float("nan")
        rows.append({"steps": b, "plan s": seconds, "error %": 100 * err})
    return rows


FIG4_COLUMNS = [
    "ground truth",
    "ABRDF pmap7",
    "ABRDF optimised",
    "ABTF optimised",
    "ABTF pmap7",
    "20x |truth - ABTF opt.|",
]


def figure4_images(entry, plans) -> list[np.ndarray]:
    """One class's row of Figure 4: (3, y, x) linear RGB images at light 45 deg, view 20 deg."""
    from cgstore.btfstore.sparse.reconstruct import (
        make_reconstructor,
        reconstruct_rows,
        stored_measurement,
    )
    from cgstore.formats import store

    m0 = plans["ABRDF"][0]
    li = int(np.argmin(np.abs(m0.light_theta - np.radians(45))))
    vi = int(np.argmin(np.abs(m0.view_theta - np.radians(20))))
    ds = store.open_dataset(entry.path, entry.group)
    truth = np.asarray(ds.reflectance[li, vi].values, np.float64)  # (3, y, x)
    ds.close()
    ny = truth.shape[1]
    images = [truth]
    for label, which in (("ABRDF", 1), ("ABRDF", 2), ("ABTF", 2), ("ABTF", 1)):
        m, plan = plans[label][0], plans[label][which]
        try:
            rec = make_reconstructor(m, plan)
            meas = stored_measurement(entry.path, entry.group, m, plan)
            img = reconstruct_rows(meas, rec, 0, ny)[li, vi].astype(np.float64)
        except Exception:  # noqa: BLE001 - e.g. a reconstruction that overflows; shown as such
            img = np.full_like(truth, np.nan)
        images.append(img)
    images.append(20 * np.abs(truth - images[3]))
    return images


def figure4(rows: list[tuple[str, list[np.ndarray]]], path_png) -> None:
    """Ground truth, ABRDF pmap7/optimised, ABTF optimised/pmap7, 20x |truth - ABTF optimised|."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cgstore.btfstore.preview import tone_map

    cols = FIG4_COLUMNS
    fig, axes = plt.subplots(
        len(rows), len(cols), figsize=(2.2 * len(cols), 2.2 * len(rows)), squeeze=False
    )
    for r, (cls, images) in enumerate(rows):
        for c, img in enumerate(images):
            ax = axes[r, c]
            failed = bool(np.isnan(img).all())
            shown = tone_map(np.moveaxis(np.nan_to_num(img), 0, -1), 1.0)
            ax.imshow(shown, interpolation="nearest")
            if failed:
                ax.set_xlabel("fails (overflows)", fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cols[c], fontsize=8)
            if c == 0:
                ax.set_ylabel(cls, fontsize=8)
    fig.tight_layout()
    fig.savefig(path_png, dpi=110)
    plt.close(fig)


def plot_lines(series: dict[str, list[tuple[float, float]]], xlabel, ylabel, title, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, pts in series.items():
        if pts:
            x, y = zip(*pts, strict=True)
            ax.plot(x, np.asarray(y) * (100 if max(y) < 5 else 1), "o-", label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="CI-scale sizes")
    ap.add_argument("--classes", default="leather,metal,stone,wood,carpet")
    ap.add_argument("--per-class", type=int, default=5)
    ap.add_argument("--size", type=int, default=None, help="texels per side")
    ap.add_argument("--direction-step", type=int, default=None, help="every n-th Dome I direction")
    ap.add_argument("--patch", type=int, default=3)
    ap.add_argument(
        "--fit-stride",
        type=int,
        default=None,
        help="step between ABTF training patches (default p: no overlap, as the paper)",
    )
    ap.add_argument("--material-ranks", default=None, help="per-material ranks, e.g. 200,100,100")
    ap.add_argument("--steps", type=int, default=None, help="Algorithm 1 step budget")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--blas-threads", type=int, default=2, help="BLAS threads (the target machine has 2 cores)"
    )
    ap.add_argument("--workdir", default=None, help="where the database is written (temp dir)")
    ap.add_argument(
        "--compression",
        default="none",
        help="of the generated database (gzip saves ~30%% on HDR float32 and every fit pass "
        "pays its decompression)",
    )
    ap.add_argument("--tag", default="", help="suffix of the result files")
    ap.add_argument("--perf-directions", type=int, default=None)
    ap.add_argument("--perf-texels", type=int, default=None)
    ap.add_argument("--perf-samples", type=int, default=None)
    ap.add_argument("--perf-rank", type=int, default=None)
    args = ap.parse_args(argv)
    with bench_lock(), measured() as total:  # one benchmark measures at a time
        return _experiment(args, total)


def _experiment(args: argparse.Namespace, total: Any) -> int:
    q = args.quick
    size = args.size or (16 if q else 32)
    step = args.direction_step or (2 if q else 1)
    ranks_m = [
        int(r) for r in (args.material_ranks or ("64,32,32" if q else "200,100,100")).split(",")
    ]
    steps = args.steps or (400 if q else 2000)
    perf = {
        "n_dir": args.perf_directions or (76**2 if q else 151**2),
        "texels": args.perf_texels or (32 if q else 256),
        "ns": args.perf_samples or (1225 if q else 1369),
        "k": args.perf_rank or (512 if q else 2048),
    }
    classes = [c.strip() for c in args.classes.split(",") if c.strip()]
    name = NAME + ("_quick" if q else "") + (f"_{args.tag}" if args.tag else "")

    from cgstore.btfstore.sampling import dome1
    from cgstore.btfstore.sparse.linear_models import fit_cluster
    from cgstore.btfstore.synthesis.database import generate_database
    from threadpoolctl import threadpool_limits

    threadpool_limits(args.blas_threads)
    sampling = dome1().subset(np.arange(0, 151, step))
    work = Path(args.workdir or tempfile.mkdtemp(prefix="btf_sparse_"))
    work.mkdir(parents=True, exist_ok=True)
    timings: list[dict[str, Any]] = []
    print(
        f"# btf_sparse: {len(classes)} classes x {args.per_class} materials, "
        f"{len(sampling)}^2 directions, {size}x{size} texels, p={args.patch}",
        flush=True,
    )
    with PeakRSS() as ph:
        db = generate_database(
            work / "db.h5",
            classes,
            args.per_class,
            sampling,
            sampling,
            size=size,
            seed=args.seed,
            overwrite=True,
            compression=args.compression,
        )
    timings.append(
        {
            "class": "all",
            "model": "-",
            "phase": "generate database",
            "s": ph.seconds,
            "peak MB": ph.peak,
            "note": f"{len(db)} materials",
        }
    )
    train, test = db.split(1)
    t1_rows, t2_rows, fig4_rows = [], [], []
    cls0 = classes[0]
    structured = next((c for c in ("leather", "stone", "carpet", "gravel") if c in classes), cls0)
    entry_s = models_s = None
    kappa_rows: list[dict[str, Any]] = []
    table1_ranks = [128, 256, 512, 1024, 2048]
    glob = None  # the global ABRDF model, merged cluster by cluster (two models in memory)
    for cls in classes:
        members = train.cluster(cls)
        models = []
        for p in (1, args.patch):
            with PeakRSS() as ph:
                models.append(
                    fit_cluster(
                        members,
                        patch_size=p,
                        fit_stride=args.fit_stride if p > 1 else None,
                        rank=2048,
                        material_ranks=ranks_m,
                    )
                )
            timings.append(
                {
                    "class": cls,
                    "model": "ABRDF" if p == 1 else "ABTF",
                    "phase": "fit",
                    "s": ph.seconds,
                    "peak MB": ph.peak,
                    "note": f"ranks {models[-1].ranks}",
                }
            )
        from cgstore.btfstore.sparse.global_model import global_model

        with PeakRSS() as ph:
            glob = global_model([models[0]] if glob is None else [glob, models[0]], 2048)
        timings.append(
            {
                "class": cls,
                "model": "ABRDF",
                "phase": "merge into the global model",
                "s": ph.seconds,
                "peak MB": ph.peak,
                "note": f"ranks {glob.ranks}",
            }
        )
        entry = test.cluster(cls)[0]
        t1_rows.append(
            table1_row(
                cls,
                entry,
                models[0],
                models[1],
                table1_ranks,
                [1024, 2048],
                min(128, models[0].ranks[0]),
            )
        )
        pm_count = None
        from cgstore.btfstore.sparse.sampling_plans import pmap_plan

        pm = pmap_plan(sampling.theta, sampling.phi, sampling.theta, sampling.phi)
        pm_count = pm.n_samples
        row, plans = table2_row(cls, entry, models, pm_count, steps, args.seed, timings)
        t2_rows.append(row)
        fig4_rows.append((cls, figure4_images(entry, plans)))
        if cls == cls0:
            # the kappa trackers of Algorithm 1 side by side, and a timed end-to-end
            # reconstruction into a btf store (first class, both models)
            from cgstore.btfstore.sparse.reconstruct import reconstruct, stored_measurement

            for label in ("ABRDF", "ABTF"):
                m, _, opt, _ = plans[label]
                kappa_rows += kappa_methods(label, m, pm_count, max(50, steps // 10), args.seed)
                meas = stored_measurement(entry.path, entry.group, m, opt)
                with PeakRSS() as ph:
                    rep = reconstruct(m, meas, work / f"rec_{label}.h5", plan=opt, overwrite=True)
                timings.append(
                    {
                        "class": cls,
                        "model": label,
                        "phase": "reconstruct -> btf store",
                        "s": ph.seconds,
                        "peak MB": ph.peak,
                        "note": f"kappa {rep.kappa[0]:.3g}, residual {rep.residual[0]:.3g}",
                    }
                )
        if cls == structured:  # the figures' class; other models are dropped (GBs each)
            entry_s, models_s = entry, models
        del models, plans
        print(f"  {cls}: done ({time.strftime('%H:%M:%S')})", flush=True)

    # Table 1 on the global model: every class's test material, the same ranks
    for cls in classes:
        t1_rows.append(table1_global_row(cls, test.cluster(cls)[0], glob, table1_ranks))
    del glob
    # figures
    RESULTS.mkdir(parents=True, exist_ok=True)
    counts = sorted({int(pm_count * f) for f in (0.25, 0.5, 1.0, 2.0)})
    samples_series = figure_samples(entry_s, models_s, counts, steps, args.seed)
    plot_lines(
        samples_series,
        "samples",
        "log Y reconstruction error [%]",
        f"{structured}: error vs samples",
        RESULTS / f"{name}_samples.png",
    )
    k_a = int(min(models_s[0].ranks[0], 0.75 * pm_count))
    budget_rows = figure_budget(
        entry_s,
        models_s[0].truncated(k_a),
        pm_count,
        [0, steps // 8, steps // 4, steps // 2, steps],
        args.seed,
    )
    plot_lines(
        {"ABRDF, Algorithm 1": [(r["plan s"], r["error %"]) for r in budget_rows]},
        "planning time [s]",
        "log Y reconstruction error [%]",
        f"{structured}: time vs error over the step budget",
        RESULTS / f"{name}_time.png",
    )
    figure4(fig4_rows, RESULTS / f"{name}_figure4.png")
    del entry_s, models_s
    import gc

    gc.collect()

    def write_report(perf_rows: list[dict[str, Any]]) -> None:
        report(
            name, args, q, size, sampling, ranks_m, steps, perf, classes, pm_count, structured,
            t1_rows, t2_rows, timings, kappa_rows, budget_rows, samples_series, perf_rows, total,
            real_rows,
        )  # fmt: skip

    real_rows = (
        real_sampling_conditioning(REAL_SAMPLING, work, size, ranks_m, steps, args.seed)
        if REAL_SAMPLING.exists()
        else []
    )
    write_report([])  # the tables and figures, before the long GEMM comparison
    # performance: reconstruction vs GEMM of the same shapes
    perf_rows = []
    for p in (1, args.patch):
        side = perf["texels"]
        k = perf["k"] if p > 1 else min(perf["k"], perf["ns"])
        perf_rows.append(
            gemm_comparison(
                perf["n_dir"], k, perf["ns"], side, side, p, max(1, 8 // p) * 4, args.seed
            )
        )
        print(f"  GEMM comparison p={p}: done ({time.strftime('%H:%M:%S')})", flush=True)
    write_report(perf_rows)
    return 0


def report(
    name, args, q, size, sampling, ranks_m, steps, perf, classes, pm_count, structured,
    t1_rows, t2_rows, timings, kappa_rows, budget_rows, samples_series, perf_rows, total,
    real_rows,
) -> None:  # fmt: skip
    """Print the tables, write ``results/<name>.json`` and ``.md``."""
    table1_ranks = [128, 256, 512, 1024, 2048]
    md: list[str] = []

    def out(text: str) -> None:
        print(text)
        md.append(text)

    t1_cols = (
        ["class", "FMF"]
        + [f"ABRDF {k}" for k in table1_ranks]
        + ["ABRDF max", "ABRDF max rank"]
        + ["ABTF 1024", "ABTF 1024 rank", "ABTF 2048", "ABTF 2048 rank"]
    )
    names = ["pmap7", "random", "optimised", "optimised from pmap7", "optimised max"]
    t2_cols = ["class", "samples"] + [
        f"{m} {c}" for m in ("ABRDF", "ABTF") for c in ["k", "proj"] + names
    ]
    k_cols = ["class"] + [f"{m} {c} kappa" for m in ("ABRDF", "ABTF") for c in names]
    out(
        "\n## Table 1: log Y relative projection errors [%] (FMF: own 128 eigen-ABRDFs; "
        "rows '(global)': the global ABRDF model, every cluster merged)\n"
    )
    out(markdown_table(t1_rows, t1_cols))
    out(f"\n## Table 2: log Y relative reconstruction errors [%] from {pm_count} samples\n")
    out(markdown_table(t2_rows, t2_cols))
    out("\n## kappa(M U) of the plans (log Y basis)\n")
    out(markdown_table(t2_rows, k_cols))
    out(
        "\n## kappa(M U) per channel (optimised: Algorithm 1 on log Y, as the paper; "
        "optimised max: on the worst channel, `plan --condition max`)\n"
    )
    ch_cols = ["class"] + [
        f"{m} {c} kappa {ch}"
        for m in ("ABRDF", "ABTF")
        for c in ("pmap7", "optimised", "optimised max")
        for ch in ("logY", "U/Y", "V/Y")
    ]
    out(markdown_table(t2_rows, ch_cols))
    if real_rows:
        out(
            "\n## Dome plans (whole lights) on the real Dome I sampling "
            "(`bonn_dome1_angles.bin`, 3 generated leather materials): kappa per channel\n"
        )
        out(
            markdown_table(
                real_rows,
                ["condition", "unit", "lights", "samples", "k", "plan s"]
                + ["kappa logY", "kappa U/Y", "kappa V/Y"],
            )
        )
    out("\n## Run time and peak RSS\n")
    out(markdown_table(timings, ["class", "model", "phase", "s", "peak MB", "note"]))
    out("\n## kappa tracking in Algorithm 1 (same basis, seed and steps per model)\n")
    out(
        markdown_table(
            kappa_rows,
            [
                "model",
                "k",
                "method",
                "steps",
                "ms / step",
                "speed-up vs dense",
                "accepted",
                "final kappa",
            ],
        )
    )
    out("\n## Step budget of Algorithm 1 (ABRDF, " + structured + ")\n")
    out(markdown_table(budget_rows, ["steps", "plan s", "error %"]))
    out("\n## Reconstruction vs one GEMM of the same shapes (float32, one channel)\n")
    out(
        markdown_table(
            perf_rows,
            [
                "model",
                "shape",
                "reconstruct s",
                "GEMM s",
                "ratio",
                "GEMM GFLOP",
                "whole-image GEMM s",
                "ratio to whole-image GEMM",
                "target ratio",
            ],
        )
    )

    def better(row, a, b):
        x, y = row.get(a), row.get(b)
        return isinstance(x, float) and isinstance(y, float) and x < y

    verdict = {
        "ABTF optimised beats ABRDF optimised": [
            r["class"] for r in t2_rows if better(r, "ABTF optimised", "ABRDF optimised")
        ],
        "ABRDF optimised beats pmap7": [
            r["class"] for r in t2_rows if better(r, "ABRDF optimised", "ABRDF pmap7")
        ],
        "ABTF optimised beats pmap7": [
            r["class"] for r in t2_rows if better(r, "ABTF optimised", "ABTF pmap7")
        ],
    }
    load_now = tuple(round(v, 2) for v in os.getloadavg())
    load_then = tuple(round(v, 2) for v in total.load_start)
    out(
        f"\nLoad average (1, 5, 15 min) at the start {load_then}, now {load_now}; "
        f"{_cpu_seconds():.0f} CPU s so far."
    )
    out("\n## Claims\n")
    for claim, where_true in verdict.items():
        out(f"- {claim}: {len(where_true)}/{len(t2_rows)} classes ({', '.join(where_true)})")
    payload = {
        "config": {
            "classes": classes,
            "per_class": args.per_class,
            "size": size,
            "directions": len(sampling),
            "patch": args.patch,
            "fit_stride": args.fit_stride or args.patch,
            "material_ranks": ranks_m,
            "steps": steps,
            "quick": q,
            "blas_threads": args.blas_threads,
            "perf": perf,
        },
        "table1": t1_rows,
        "table2": t2_rows,
        "timings": timings,
        "budget": budget_rows,
        "kappa_methods": kappa_rows,
        "samples_series": samples_series,
        "perf": perf_rows,
        "claims": verdict,
        "real_sampling_plans": real_rows,
        "run": {
            "load_start": list(total.load_start),
            "load_now": list(os.getloadavg()),
            "cpu_s_so_far": _cpu_seconds(),
        },
    }
    path = save(name, payload)
    (RESULTS / f"{name}.md").write_text("\n".join(md) + "\n")
    print(f"\nwrote {path}, {name}.md and {name}_{{samples,time,figure4}}.png in {RESULTS}")


if __name__ == "__main__":
    raise SystemExit(main())

"""BTF enlargement (Steinhausen et al.): Table 1 on generated wood, with E_ref, run times, renders.

A wood BTF whose grain is larger than the sample region is generated and
stored; the sample region S is measured completely, the target region is
reconstructed from S and the constraint images, and the average ABRDF RMSE
(Eq. 11, in the log range-reduced space the method works in) is reported for

- (1) texture optimisation only, (2) plus statistical synthesis, (3) the
  method's output, Algorithm 1's R' (the last statistical synthesis), and
  beside it the last QP solution (the earlier output),
- for the constraint sets top light/top view, top + 9 random, mean colour,
  with the paper's choices (Kwatra's robust re-weighting r = 0.8, the
  Portilla-Simoncelli statistics) and, as extra rows, what each choice
  changes: plain least squares (r = 2) and the old subset of statistics
  (subband histograms) for ``top``, and the mean colour image as Eq. 10's
  sum over the lights and as the average of the coded images for ``mean``
  (``--no-variants`` leaves them out),
- against ``E_ref``, the error of the rank-k SVD of the target itself (the
  compressed ground truth; the paper's references have 64 components),

with the run time of each stage, and PNG renders of the compressed ground
truth and of every result on a flat patch and on a cylinder.

Settings (``--setting``):

- ``128`` (the paper's faster setting, Fig. 3c): Dome I 151 x 151, a 128 x 256
  wood, sample ``0,0,128,128``, target ``128,0,128,128`` (the neighbouring
  region of the same size), rank 64;
- ``512`` (Fig. 3b): Dome I, a 512 x 512 wood, sample the central 256 x 256,
  target the whole 512 x 512, rank 64;
- ``--quick``: 16 Dome I directions (every 10th, 256 views), a 32 x 64 wood,
  sample ``0,0,32,32``, target ``32,0,32,32``, rank 48.

lambda is the paper's 20 000 for Dome I and the same constraint/neighbourhood
ratio (``20000 * views / 22801``) for the reduced quick sampling.

    python benchmarks/btf_enlarge.py --quick
    python benchmarks/btf_enlarge.py --setting 128 --store-dir /big/disk   # 21 min, 1.2 GB RSS

(2026-12-16, 2 cores shared with other work, load 2-3: 1256 s in all, of which generation
30 s, the sample SVD 346 s, E_ref 570 s and each constraint set ~65 s; needs ~22 GB of disk.
That was before the robust re-weighting, the full PS statistics and the variant rows; each
constraint set's synthesis now costs more, see the ``--quick`` timings.)

``--directions-step N`` keeps every N-th Dome I direction (e.g. ``--setting 128
--directions-step 10``: the 128 x 128 regions and rank 64 of the paper's
setting with 16 x 16 directions, a medium-size check of the synthesis).

The generation of the 128 setting's store is not part of the method: with
``--store-dir`` it is done once and reused (its time is then reported as 0).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _report import RESULTS, bench_lock, markdown_table, measured, save  # noqa: E402

GROUP = "btf/wood"

#: The paper's Table 1 (c), wood: E_ref and (1), (2), (3) per constraint set.
PAPER_WOOD = {
    "E_ref": 0.0029,
    "top": (0.0132, 0.0161, 0.0158),
    "random10": (0.0117, 0.0151, 0.0155),
    "mean": (1.0072, 1.0058, 1.0064),
}

#: (constraint set, variant name, enlarge_btf options): the paper's rows, then what changes.
PAPER_RUNS: list[tuple[str, str, dict[str, Any]]] = [
    ("top", "paper", {}),
    ("random10", "paper", {}),
    ("mean", "paper", {}),
]
VARIANT_RUNS: list[tuple[str, str, dict[str, Any]]] = [
    ("top", "L2 (r = 2)", {"robust_exponent": 2.0}),
    ("top", "PS subset", {"statistics": "subset"}),
    ("mean", "Eq. 10 sum", {"mean_colour": "sum"}),
    ("mean", "coded mean", {"mean_colour": "coded"}),
]

SETTINGS: dict[str, dict[str, Any]] = {
    "quick": dict(
        directions=np.arange(0, 151, 10),
        size=(32, 64),
        sample="0,0,32,32",
        target="32,0,32,32",
        rank=48,
    ),
    "128": dict(
        directions=None, size=(128, 256), sample="0,0,128,128", target="128,0,128,128", rank=64
    ),
    "512": dict(directions=None, size=(512, 512), sample="128,128,256,256", target=None, rank=64),
}


# --------------------------------------------------------------------------- rendering


def _pixel_values(
    U: np.ndarray, Z: np.ndarray, rows: np.ndarray, ys: np.ndarray, xs: np.ndarray, model: Any
) -> np.ndarray:
    """Linear RGB (P, 3) of factor rows ``rows`` (P, 3) at texels (ys, xs)."""
    z = Z[:, ys, xs]  # (k, P)
    coded = np.einsum("pck,kp->pc", U[rows], z)
    return model.decode(coded, axis=1)


def render_flat(
    U: np.ndarray, Z: np.ndarray, pair: tuple[int, int], n_view: int, model: Any
) -> np.ndarray:
    """(H, W, 3) image of one (light, view) pair: the material on a flat patch."""
    k, H, W = Z.shape
    yy, xx = np.mgrid[0:H, 0:W]
    base = (pair[0] * n_view + pair[1]) * 3
    rows = np.broadcast_to(base + np.arange(3), (H * W, 3))
    return _pixel_values(U, Z, rows, yy.ravel(), xx.ravel(), model).reshape(H, W, 3)


def render_cylinder(
    U: np.ndarray,
    Z: np.ndarray,
    lights: Any,
    views: Any,
    model: Any,
    *,
    pixels: int = 160,
    light_dir: tuple[float, float, float] = (-0.45, 0.35, 0.82),
) -> np.ndarray:
    """(pixels, pixels, 3) orthographic image of a vertical cylinder wrapped in the texture.

    The texture's x runs around the visible half circumference and y along
    the axis; per pixel the local light and view directions pick the
    nearest sampled (light, view) pair (no interpolation).
    """
    from cgstore.btfstore.sampling import nearest_directions

    k, H, W = Z.shape
    u = (np.arange(pixels) + 0.5) / pixels * 2 - 1  # across the cylinder
    rows_px = np.arange(pixels)
    a = np.arcsin(u)
    normal = np.stack([np.sin(a), np.zeros_like(a), np.cos(a)], axis=1)
    tangent = np.stack([np.cos(a), np.zeros_like(a), -np.sin(a)], axis=1)
    axis = np.array([0.0, 1.0, 0.0])
    light = np.asarray(light_dir, float) / np.linalg.norm(light_dir)
    view = np.array([0.0, 0.0, 1.0])

    def local(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lx, ly, lz = tangent @ d, np.full(pixels, axis @ d), normal @ d
        return np.arccos(np.clip(lz, -1, 1)), np.arctan2(ly, lx), lz

    lt, lp, lz = local(light)
    vt, vp, _ = local(view)
    li = nearest_directions(lights, lt, lp)
    vi = nearest_directions(views, vt, vp)
    tex_x = np.clip(((a + np.pi / 2) / np.pi * W).astype(int), 0, W - 1)
    tex_y = np.clip((rows_px / pixels * H).astype(int), 0, H - 1)
    yy = np.repeat(tex_y, pixels)
    xx = np.tile(tex_x, pixels)
    base = np.tile((li * len(views) + vi) * 3, pixels)
    rows = base[:, None] + np.arange(3)
    img = _pixel_values(U, Z, rows, yy, xx, model).reshape(pixels, pixels, 3)
    return img * np.tile(lz > 0, (pixels, 1))[..., None]


def write_renders(
    path: Path, panels: list[tuple[str, np.ndarray, np.ndarray]], exposure: float
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cgstore.btfstore.preview import tone_map

    fig, axes = plt.subplots(2, len(panels), figsize=(2.6 * len(panels), 5.4))
    for j, (name, flat, cyl) in enumerate(panels):
        axes[0, j].imshow(tone_map(flat, exposure), interpolation="nearest")
        axes[1, j].imshow(tone_map(cyl, exposure), interpolation="nearest")
        axes[0, j].set_title(name, fontsize=9)
        for ax in axes[:, j]:
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_time_error(path: Path, rows: list[dict[str, Any]], e_ref: float) -> None:
    """Error of stages (1)-(3) against the time to reach them, one line per constraint set."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for row in rows:
        errs = [row["(1) TO"], row["(2) TO+SS"], row["(3) R'"]]
        ax.plot(
            row["stage times s"], errs, marker="o", label=f"{row['constraints']} {row['variant']}"
        )
        for t, e, name in zip(row["stage times s"], errs, ("1", "2", "3"), strict=True):
            ax.annotate(name, (t, e), textcoords="offset points", xytext=(3, 3), fontsize=8)
    ax.axhline(e_ref, color="k", ls=":", label="E_ref (rank-k truth)")
    ax.set_xlabel("time to reach the stage [s] (sample SVD + inputs + TO (+ SS/QP))")
    ax.set_ylabel("average ABRDF RMSE (Eq. 11)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# --------------------------------------------------------------------------- the run


def run(
    setting: str,
    work: Path,
    *,
    seed: int = 0,
    store_dir: Path | None = None,
    directions_step: int = 1,
    variants: bool = True,
) -> dict[str, Any]:
    from cgstore.btfstore import sampling
    from cgstore.btfstore.enlarge.error import region_rmse
    from cgstore.btfstore.enlarge.inputs import crop_btf, parse_region, sample_svd
    from cgstore.btfstore.enlarge.pipeline import enlarge_btf
    from cgstore.btfstore.synthesis import generator
    from cgstore.btfstore.synthesis.materials import make_material
    from cgstore.formats.color_models import color_model_from_config

    cfg = SETTINGS[setting]
    dirs = sampling.dome1()
    if directions_step > 1:
        dirs = dirs.subset(np.arange(0, len(dirs), directions_step))
    elif cfg["directions"] is not None:
        dirs = dirs.subset(cfg["directions"])
    ny, nx = cfg["size"]
    sample = parse_region(cfg["sample"])
    target = parse_region(cfg["target"] or f"0,0,{nx},{ny}")
    store_path = (store_dir or work) / f"wood_{setting}_{len(dirs)}dirs_seed{seed}.h5"
    t_generate = 0.0
    if store_dir is None or not store_path.exists():
        # grain period 1.5 sample widths: larger than the sample region
        rings = nx / (1.5 * sample.w)
        material = make_material("wood", (ny, nx), seed=seed, rings=rings, warp=0.6)
        t0 = time.perf_counter()
        generator.write_generated(
            store_path, GROUP, material, dirs, dirs, overwrite=True, compression="none"
        )
        t_generate = time.perf_counter() - t0
        print(
            f"generated {ny} x {nx} wood, {len(dirs)} x {len(dirs)} directions in "
            f"{t_generate:.1f} s",
            file=sys.stderr,
        )

    # E_ref: the rank-k SVD of the target itself
    t0 = time.perf_counter()
    crop_btf(store_path, GROUP, target, work / "target.h5", overwrite=True, compression="none")
    ref = sample_svd(work / "target.h5", "btf/sample", cfg["rank"])
    e_ref, ref_bias = region_rmse(
        store_path, GROUP, target, ref.U, ref.Z, ref.color_model, with_bias=True
    )
    t_ref = time.perf_counter() - t0

    model = color_model_from_config(ref.color_model)
    n_view = len(dirs)
    flat_pair = (
        int(sampling.nearest_directions(dirs, np.array([np.radians(45.0)]), np.array([0.0]))[0]),
        int(np.argmin(dirs.theta)),
    )
    panels = [
        (
            "ground truth (rank-k)",
            render_flat(ref.U, ref.Z, flat_pair, n_view, model),
            render_cylinder(ref.U, ref.Z, dirs, dirs, model),
        )
    ]
    # the sample's SVD (Eq. 8) is shared by the three constraint sets
    t0 = time.perf_counter()
    crop_btf(store_path, GROUP, sample, work / "sample.h5", overwrite=True, compression="none")
    sample_factors = sample_svd(work / "sample.h5", "btf/sample", cfg["rank"])
    t_sample = time.perf_counter() - t0
    rows: list[dict[str, Any]] = []
    details: dict[str, Any] = {}
    top_paper: float | None = None
    for kind, variant, options in PAPER_RUNS + (VARIANT_RUNS if variants else []):
        with measured() as m:
            res = enlarge_btf(
                store_path,
                GROUP,
                sample,
                work / f"enlarged_{kind}.h5",
                constraints=kind,
                target_region=target,
                rank=cfg["rank"],
                seed=seed,
                overwrite=True,
                sample=sample_factors,
                **options,
            )
        U = res.inputs.sample.U
        errs, bias = region_rmse(
            store_path,
            GROUP,
            target,
            U,
            [res.Z_texture, res.Z_synthesis, res.Z_final, res.Z_qp],
            res.inputs.sample.color_model,
            with_bias=True,
        )
        s = res.seconds
        t_stage1 = t_sample + s["inputs"] + s["texture_optimisation"]
        stage_times = [
            t_stage1,
            t_stage1 + res.alternation.synthesis_seconds[0],
            t_stage1 + s["synthesis_and_qp"],
        ]
        if kind == "top" and variant == "paper":
            top_paper = errs[2]
        row = {
            "constraints": kind,
            "variant": variant,
            "images": len(res.inputs.constraints.pairs),
            "(1) TO": errs[0],
            "(2) TO+SS": errs[1],
            "(3) R'": errs[2],
            "(3) last QP": errs[3],
            "E_ref": e_ref,
            "(3) / top (3)": errs[2] / top_paper if top_paper else float("nan"),
            "QP / top QP": float("nan"),
            "bias logY (3)": float(bias[2, 0]),
            "bias U/Y (3)": float(bias[2, 1]),
            "bias V/Y (3)": float(bias[2, 2]),
            "bias logY QP": float(bias[3, 0]),
            "constraint images s": s["inputs"],
            "TO s": s["texture_optimisation"],
            "SS+QP s": s["synthesis_and_qp"],
            "total s": m.wall_s,
            "CPU s": m.cpu_s,
            "load": round(m.load_end[0], 2),
            "QP iters": len(res.alternation.changes),
            "R' residual": res.final_residual(),
            "stage times s": stage_times,
        }
        rows.append(row)
        details[f"{kind} {variant}"] = res.summary()
        print(markdown_table([row], list(row)[:-1]), file=sys.stderr)
        if variant != "paper":
            continue
        if kind == "top":
            for label, Zs in (("top (1) TO", res.Z_texture), ("top (2) TO+SS", res.Z_synthesis)):
                panels.append(
                    (
                        label,
                        render_flat(U, Zs, flat_pair, n_view, model),
                        render_cylinder(U, Zs, dirs, dirs, model),
                    )
                )
        panels.append(
            (
                f"{kind} (3)",
                render_flat(U, res.Z_final, flat_pair, n_view, model),
                render_cylinder(U, res.Z_final, dirs, dirs, model),
            )
        )
    top_qp = next(r["(3) last QP"] for r in rows if r["constraints"] == "top")
    for r in rows:
        r["QP / top QP"] = r["(3) last QP"] / top_qp
    exposure = 1.0 / max(float(np.percentile(panels[0][1], 95)), 1e-6)
    tag = setting if directions_step == 1 else f"{setting}_step{directions_step}"
    png = RESULTS / f"btf_enlarge_{tag}.png"
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_renders(png, panels, exposure)
    plot_time_error(RESULTS / f"btf_enlarge_{tag}_time_error.png", rows, e_ref)
    return {
        "setting": setting,
        "texture": [ny, nx],
        "directions": len(dirs),
        "sample_region": sample.as_text(),
        "target_region": target.as_text(),
        "rank": cfg["rank"],
        "lambda": details["top paper"]["lambda"],
        "generate_s": t_generate,
        "reference_s": t_ref,
        "reference_bias": ref_bias.tolist(),
        "sample_svd_s": t_sample,
        "rows": rows,
        "details": details,
        "paper_wood": PAPER_WOOD,
        "png": str(png),
        "time_error_png": str(RESULTS / f"btf_enlarge_{tag}_time_error.png"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small setting (a few minutes)")
    parser.add_argument("--setting", choices=["128", "512"], default="128")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--directions-step",
        type=int,
        default=1,
        help="use every N-th Dome I direction (1: all 151; --quick uses 10)",
    )
    parser.add_argument("--work-dir", default=None, help="folder for temporary stores")
    parser.add_argument(
        "--no-variants",
        action="store_true",
        help="only the paper's rows (no r = 2, PS subset, Eq. 10 sum, coded mean rows)",
    )
    parser.add_argument(
        "--store-dir",
        default=None,
        help="keep the generated BTF here and reuse it on the next run (the 128 setting's "
        "128 x 256 Dome I wood is 9 GB, stored uncompressed so every pass reads at page-cache "
        "speed)",
    )
    args = parser.parse_args(argv)
    setting = "quick" if args.quick else args.setting
    tag = setting if args.directions_step == 1 else f"{setting}_step{args.directions_step}"
    with bench_lock(), tempfile.TemporaryDirectory(dir=args.work_dir) as tmp:
        t0 = time.perf_counter()
        store_dir = Path(args.store_dir) if args.store_dir else None
        if store_dir is not None:
            store_dir.mkdir(parents=True, exist_ok=True)
        out = run(
            setting,
            Path(tmp),
            seed=args.seed,
            store_dir=store_dir,
            directions_step=args.directions_step,
            variants=not args.no_variants,
        )
        out["total_s"] = time.perf_counter() - t0
    cols = [
        "constraints",
        "variant",
        "images",
        "(1) TO",
        "(2) TO+SS",
        "(3) R'",
        "(3) last QP",
        "E_ref",
        "(3) / top (3)",
        "QP / top QP",
    ]
    times = [
        "constraints",
        "variant",
        "constraint images s",
        "TO s",
        "SS+QP s",
        "total s",
        "CPU s",
        "load",
        "QP iters",
        "R' residual",
    ]
    paper = [
        {
            "constraints": k,
            "(1) TO": v[0],
            "(2) TO+SS": v[1],
            "(3)": v[2],
            "E_ref": PAPER_WOOD["E_ref"],
            "(3) / top (3)": v[2] / PAPER_WOOD["top"][2],
        }
        for k, v in PAPER_WOOD.items()
        if k != "E_ref"
    ]
    text = "\n\n".join(
        [
            f"## BTF enlargement, setting {setting}: {out['texture'][0]} x {out['texture'][1]} "
            f"wood, {out['directions']} x {out['directions']} directions, sample "
            f"{out['sample_region']}, target {out['target_region']}, rank {out['rank']}, "
            f"lambda {out['lambda']:.1f}",
            "Average ABRDF RMSE (Eq. 11, log range-reduced space):",
            markdown_table(out["rows"], cols),
            "Mean signed error of the final result per coded channel (brightness / colour shift):",
            markdown_table(
                out["rows"],
                [
                    "constraints",
                    "variant",
                    "bias logY (3)",
                    "bias U/Y (3)",
                    "bias V/Y (3)",
                    "bias logY QP",
                ],
            ),
            "Run times [s] (generation " + f"{out['generate_s']:.1f} s, sample crop + SVD "
            f"{out['sample_svd_s']:.1f} s (shared), E_ref {out['reference_s']:.1f} s, whole "
            f"benchmark {out['total_s']:.1f} s):",
            markdown_table(out["rows"], times),
            "Paper, Table 1 (c) wood (measured wood, Dome I, 128 x 128):",
            markdown_table(
                paper, ["constraints", "(1) TO", "(2) TO+SS", "(3)", "E_ref", "(3) / top (3)"]
            ),
            f"Renders: {out['png']}; time vs error: {out['time_error_png']}",
        ]
    )
    print(text)
    save(f"btf_enlarge_{tag}", out)
    (RESULTS / f"btf_enlarge_{tag}.md").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

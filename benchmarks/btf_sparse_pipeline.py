"""The sparse pipeline from Bonn DFMF files, out of core: peak memory beside a full decode's size.

Three Dome I materials (151 x 151 directions, ``--size`` texels a side) are
written as Bonn DFMF files by cgstore's own writer, from synthetic factors
of one cluster (each material's eigen-ABRDFs span a common subspace plus
its own part, ranks 128 / 64 / 64 in log Y, U/Y, V/Y). Then, each command a
separate ``cgstore`` process whose peak RSS (``ru_maxrss``), wall and CPU
seconds are recorded:

1. ``cgstore convert m<i>.btf d<i>.h5`` (three ``btf_factors`` stores);
2. ``cgstore btf fit-basis d1.h5 d2.h5`` on the factor stores, decoded block
   by block (``--rows-per-block``);
3. ``cgstore btf plan --device dome`` (whole lights);
4. ``cgstore btf reconstruct`` with the third store as the measurement, into
   ``btf_factors``;

and the anchor, the path without block decoding: ``cgstore btf decode`` of
the two training stores into full ``btf`` stores, then ``fit-basis`` on
those. Every row reports the size of one material decoded whole (float32)
beside the peak.

    python benchmarks/btf_sparse_pipeline.py --quick   # 32 x 32 texels, about a minute
    python benchmarks/btf_sparse_pipeline.py           # 64 x 64 texels (1.1 GB decoded)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _report import RESULTS, bench_lock, markdown_table, measured, save  # noqa: E402

NAME = "btf_sparse_pipeline"

#: Runs one cgstore command and writes its own peak RSS [KiB] to $CGSTORE_PEAK_FILE.
_WRAPPER = (
    "import os, resource, sys\n"
    "from cgstore.tools.cli import main\n"
    "rc = main(sys.argv[1:])\n"
    "open(os.environ['CGSTORE_PEAK_FILE'], 'w').write(\n"
    "    str(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))\n"
    "sys.exit(rc)\n"
)


def synthetic_dfmf(folder: Path, n: int, size: int, seed: int) -> list[Path]:
    """``n`` DFMF files of one synthetic cluster (Dome I, ``size`` x ``size`` texels)."""
    from cgstore.btfstore.sampling import dome1
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.readers.ubo2014 import write_ubo2014
    from cgstore.formats.schemas import btf_factors

    rng = np.random.default_rng(seed)
    s = dome1()
    rows = len(s) ** 2
    ranks = (128, 64, 64)
    common = [np.linalg.qr(rng.standard_normal((rows, 2 * r)))[0] for r in ranks]
    theta, phi = s.theta.astype(np.float32), s.phi.astype(np.float32)
    paths = []
    for m in range(n):
        U = np.zeros((3, rows, max(ranks)), np.float32)
        V = np.zeros((3, max(ranks), size, size), np.float32)
        S = np.zeros((3, max(ranks)), np.float32)
        for c, r in enumerate(ranks):
            own = common[c] @ rng.standard_normal((2 * r, r)) + 0.1 * rng.standard_normal((rows, r))
            U[c, :, :r] = np.linalg.qr(own)[0]
            V[c, :r] = np.linalg.qr(rng.standard_normal((size * size, r)))[0].T.reshape(
                r, size, size
            )
            S[c, :r] = np.geomspace(size * 4.0, size * 0.04, r) / (1 + 3 * (c > 0))
        model = get_color_model("yuv_log")
        ds = btf_factors.from_numpy(
            U.astype(np.float16), S, V, theta, phi, theta, phi,
            channel=("R", "G", "B"), rank=np.array(ranks), color_space=model.color_space,
            color_model=model.config(), sampling="dome1",
        )  # fmt: skip
        path = folder / f"m{m + 1}.btf"
        write_ubo2014(path, {"btf/m": ds}, overwrite=True)
        paths.append(path)
    return paths


def run(args: list[str], cwd: Path) -> dict[str, Any]:
    """One ``cgstore`` command in its own process: wall, CPU seconds, peak RSS [MiB]."""
    peak_file = cwd / ".peak"
    env = dict(os.environ, CGSTORE_PEAK_FILE=str(peak_file))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _WRAPPER, *args], cwd=cwd, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode:
        raise RuntimeError(f"cgstore {' '.join(args)} failed:\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {
        "command": "cgstore " + " ".join(args),
        "s": wall,
        "CPU s": cpu,
        "peak MB": int(peak_file.read_text()) / 1024.0,
        "stdout": done.stdout,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="32 x 32 texels")
    ap.add_argument("--size", type=int, default=None, help="texels a side (default 64)")
    ap.add_argument("--rows-per-block", type=int, default=8)
    ap.add_argument("--rank", type=int, default=256, help="basis vectors per channel")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", default=None)
    ap.add_argument(
        "--no-anchor", action="store_true", help="skip the decode-whole path (its own run)"
    )
    args = ap.parse_args(argv)
    size = args.size or (32 if args.quick else 64)
    name = NAME + ("_quick" if args.quick else "") + ("_no_anchor" if args.no_anchor else "")
    work = Path(args.workdir or tempfile.mkdtemp(prefix="btf_sparse_pipeline_"))
    work.mkdir(parents=True, exist_ok=True)
    rpb = str(args.rows_per_block)
    fit = ["--cluster", "synthetic", "--unlabelled", "--rank", str(args.rank)]
    fit += ["--material-ranks", "128,64,64", "--rows-per-block", rpb, "--force"]
    rows: list[dict[str, Any]] = []
    with bench_lock(), measured() as total:
        dfmf = synthetic_dfmf(work, 3, size, args.seed)
        for i, path in enumerate(dfmf, 1):
            rows.append(run(["convert", path.name, f"d{i}.h5", "--force"], work))
        rows.append(run(["btf", "fit-basis", "d1.h5", "d2.h5", "-o", "basis.h5", *fit], work))
        samples = str(2 * args.rank)  # rounded up to whole lights of 151 views
        plan = ["btf", "plan", "basis.h5", "--device", "dome", "--samples", samples]
        rows.append(run([*plan, "--steps", "200", "--json"], work))
        rows.append(
            run(
                ["btf", "reconstruct", "basis.h5", "basis.h5", "d3.h5", "rec.h5", "--output",
                 "btf_factors", "--rows-per-block", rpb, "--force", "--json"],
                work,
            )
        )  # fmt: skip
        # the anchor: decode whole, then fit on the decoded btf stores
        for i in () if args.no_anchor else (1, 2):
            rows.append(run(["btf", "decode", f"d{i}.h5", f"full{i}.h5", "--force"], work))
        if not args.no_anchor:
            rows.append(
                run(["btf", "fit-basis", "full1.h5", "full2.h5", "-o", "basis_full.h5", *fit], work)
            )
    full_mb = 151**2 * 3 * size * size * 4 / 2**20
    for r in rows:
        r["full decode MB"] = full_mb
        r["peak / full decode"] = r["peak MB"] / full_mb
    plan_info = json.loads(next(r for r in rows if " plan " in r["command"])["stdout"])
    md = [
        f"# Sparse pipeline from DFMF files: 151 x 151 directions, {size} x {size} texels, "
        f"rank {args.rank}, {args.rows_per_block} texel rows a block",
        "",
        markdown_table(
            rows, ["command", "s", "CPU s", "peak MB", "full decode MB", "peak / full decode"]
        ),
        "",
        f"plan kappa per channel: {plan_info['kappa']}; load {total.load_start} -> "
        f"{total.load_end}, {total.wall_s:.0f} s wall, {total.cpu_s:.0f} s CPU in all",
    ]
    print("\n".join(md))
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.md").write_text("\n".join(md) + "\n")
    save(
        name,
        {
            "size": size,
            "rank": args.rank,
            "rows_per_block": args.rows_per_block,
            "rows": rows,
            "plan": plan_info,
            "total": total.as_dict(),
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Every BTF algorithm on the same BTF stored in three layouts: no layout may be pathological.

One generated BTF (procedural stone, 13 x 13 directions, 128 x 128 texels,
linear RGB, gzip:1 like the store's default) is written three times:

- **image-major**: one chunk per image (1 x 1 x 3 x 128 x 128), as camera
  image folders arrive and as the ``btf`` schema's default chunks;
- **ABRDF-major**: one chunk per texel (13 x 13 x 3 x 1 x 1), the BDI-like layout;
- **texel-major**: all directions x 8 texel rows (13 x 13 x 3 x 8 x 128), cgstore's
  column-block layout.

Per layout it times (CPU-seconds of this process, wall seconds, load average):
``compress_btf`` by EM-PCA (defaults; and streamed, ``cache_bytes=0``, so every
pass reads the file) and by eigenspace merging (ranks 5,3,3 as in the issue),
the decode of a region from those factors (:func:`formats.btf_decode.decoded_btf`),
the sparse ABRDF fit (:func:`btfstore.sparse.linear_models.material_model`) and
the enlargement sample SVD (:func:`btfstore.enlarge.inputs.sample_svd`, in
memory and by merging). Each row also says how the matrix view read the layout
(``read_plan``: aligned blocks, chunk-aligned bands or a scratch rechunk) and
its CPU time relative to the best layout of that algorithm (target <= 1.5x).

    python benchmarks/btf_layouts.py            # ~3 min on 2 loaded cores
    python benchmarks/btf_layouts.py --size 64  # smaller texture

Writes ``results/btf_layouts_<size>.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _report import RESULTS, bench_lock, markdown_table, measured, save  # noqa: E402

GROUP = "btf/stone"
RANKS = "5,3,3"


def layouts(n: int, side: int) -> dict[str, dict[str, int]]:
    """The three storage layouts (chunks per dimension) of an n x n direction, side^2 BTF."""
    return {
        "image-major": {"light": 1, "view": 1, "channel": 3, "y": side, "x": side},
        "ABRDF-major": {"light": n, "view": n, "channel": 3, "y": 1, "x": 1},
        "texel-major": {"light": n, "view": n, "channel": 3, "y": min(8, side), "x": side},
    }


def make_data(folder: Path, side: int) -> dict[str, Path]:
    """Write the BTF once per layout; returns layout -> file."""
    from cgstore.btfstore.sampling import ring_sampling
    from cgstore.btfstore.synthesis import generator
    from cgstore.formats import store

    dirs = ring_sampling("13 directions", ((0.0, 1, 0.0), (35.0, 6, 0.0), (65.0, 6, 30.0)))
    ds = generator.generated_btf("stone", dirs, dirs, size=side, seed=0).compute()
    paths = {}
    for name, chunks in layouts(len(dirs), side).items():
        path = folder / f"{name}.h5"
        store.write_dataset(
            path, GROUP, ds, if_exists="replace_file", chunks=chunks, compression="gzip:1"
        )
        paths[name] = path
    return paths


def algorithms(path: Path, work: Path) -> dict[str, Any]:
    """name -> callable returning a dict of extras (read plan, error)."""
    from cgstore.btfstore.enlarge.inputs import sample_svd
    from cgstore.btfstore.factorize.compress import compress_btf
    from cgstore.btfstore.sparse.linear_models import material_model
    from cgstore.formats.btf_decode import decoded_btf
    from cgstore.formats.color_models import get_color_model

    factors = work / f"{path.stem}.factors.h5"

    def compress(method: str, **options: Any):
        def run() -> dict[str, Any]:
            rep = compress_btf(
                path, GROUP, factors, "btf_factors/f", ranks=RANKS, method=method,
                overwrite=True, **options,
            )  # fmt: skip
            return {
                "read_plan": (rep.read_plan or {}).get("mode"),
                "passes": rep.groups[0].passes,
                "rel_error": rep.groups[0].relative_error,
            }

        return run

    def decode() -> dict[str, Any]:
        out = decoded_btf(factors, "btf_factors/f", [0, 1, 2, 3], None, "32,32,32,32", None)
        return {"shape": list(out.reflectance.shape)}

    def sparse() -> dict[str, Any]:
        config = get_color_model("yuv_log").config()
        model = material_model((str(path), GROUP), 0, 8, color_model=config)
        return {"rank": int(model.S.size)}

    def enlarge(method: str):
        def run() -> dict[str, Any]:
            svd = sample_svd(path, GROUP, 16, method=method)
            return {"rank": int(svd.S.size)}

        return run

    return {
        "EM-PCA (compress defaults)": compress("empca"),
        "EM-PCA streamed (cache_bytes=0)": compress("empca", cache_bytes=0),
        "merge (compress)": compress("merge"),
        "decode region (btf_decode)": decode,
        "sparse ABRDF fit (material_model)": sparse,
        "enlarge sample_svd numpy": enlarge("numpy"),
        "enlarge sample_svd merge": enlarge("merge"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=128, help="texels per side")
    parser.add_argument("--work", default=None, help="folder for the three files")
    args = parser.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="btf_layouts_"))
    work.mkdir(parents=True, exist_ok=True)
    paths = make_data(work, args.size)
    rows: list[dict[str, Any]] = []
    with bench_lock():
        for layout, path in paths.items():
            for name, fn in algorithms(path, work).items():
                with measured() as m:
                    extra = fn()
                row = {"algorithm": name, "layout": layout, **m.as_dict(), **extra}
                rows.append(row)
                print(
                    f"{name:36s} {layout:12s} cpu {m.cpu_s:6.2f} s wall {m.wall_s:6.2f} s "
                    f"load {m.load_start[0]:.1f} {extra}",
                    file=sys.stderr,
                    flush=True,
                )
    best = {}
    for r in rows:
        best[r["algorithm"]] = min(best.get(r["algorithm"], np.inf), r["cpu_s"])
    for r in rows:
        r["cpu / best layout"] = r["cpu_s"] / best[r["algorithm"]]
        r["load"] = f"{r['load_start'][0]:.1f}-{r['load_end'][0]:.1f}"
    rows.sort(key=lambda r: (r["algorithm"], r["layout"]))
    columns = ["algorithm", "layout", "cpu_s", "wall_s", "load", "cpu / best layout"]
    columns += ["read_plan", "passes"]
    table = markdown_table(rows, columns)
    print(table)
    worst = max(r["cpu / best layout"] for r in rows)
    print(f"worst layout / best layout (CPU): {worst:.2f}x (target <= 1.5x)")
    name = f"btf_layouts_{args.size}"
    save(name, {"size": args.size, "ranks": RANKS, "rows": rows, "worst_ratio": worst})
    (RESULTS / f"{name}.md").write_text(table + f"\n\nworst / best: {worst:.2f}x\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Peak memory of ``cgstore btf enlarge`` on a btf_factors store whose full decode is 2.2 GB.

A synthetic rank-32 factor store (Dome I, 151 x 151 directions, 64 x 128 texels, log Y + U/Y +
V/Y) is enlarged from ``0,0,32,32`` to ``32,0,32,32`` at rank 32 in a subprocess; its ``--json``
summary gives the whole-decode size, the largest block read and the peak RSS.

    python benchmarks/btf_enlarge_memory.py

(2026-12-25, 2 cores, load 3.6-4.9: 793 MiB peak RSS, largest block 16.7 MiB, 33 blocks,
whole decode 2138 MiB, 63 s.)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import bench_lock, machine, save  # noqa: E402

CGSTORE = str(Path(sys.executable).with_name("cgstore"))


def write_store(path: Path, height: int = 64, width: int = 128, k: int = 32) -> None:
    from cgstore.btfstore import sampling
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.schemas import btf_factors
    from cgstore.formats.store import write_datasets

    d = sampling.dome1()
    n = len(d)
    rng = np.random.default_rng(0)
    U = np.linalg.qr(rng.standard_normal((n * n, k)))[0]
    U = np.stack([U] * 3).astype(np.float32)
    S = np.stack([np.geomspace(200, 1, k), np.geomspace(5, 0.05, k), np.geomspace(5, 0.05, k)])
    yy, xx = np.mgrid[0:height, 0:width]
    V = np.stack([np.sin((c + 1) * (xx / 9.0 + np.sin(yy / 7.0)) + c) for c in range(k)])
    V = V.reshape(k, -1)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    V = np.stack([V.reshape(k, height, width)] * 3).astype(np.float32)
    model = get_color_model("yuv_log")
    ds = btf_factors.from_numpy(
        U, S, V, d.theta, d.phi, d.theta, d.phi,
        color_space=model.color_space, color_model=model.config(), sampling="dome1",
    )  # fmt: skip
    write_datasets(path, {"btf_factors/f": ds})


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        write_store(work / "f.h5")
        with bench_lock():
            t0 = time.time()
            run = subprocess.run(
                [CGSTORE, "btf", "enlarge", str(work / "f.h5"), str(work / "o.h5"),
                 "--sample-region", "0,0,32,32", "--target-region", "32,0,32,32", "--rank", "32",
                 "--qp-iter", "2", "--max-iter", "3", "--json", "--force"],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            wall = time.time() - t0
            load = machine()["load_average"]
    memory = json.loads(run.stdout)["memory"]
    out = {"memory": memory, "wall_s": wall, "load_average": load}
    print(json.dumps(out, indent=1))
    save("btf_enlarge_memory", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Bonn DFMF I/O and decoding: cgstore's reader/decoders against a plain numpy anchor.

Generates per-channel factors of a BTF (random orthonormal U and V, decaying
singular values, the paper's log Y, U/Y, V/Y colour model), writes them as a
half-precision DFMF file with cgstore's writer and measures:

- ``write dfmf``: cgstore's DFMF writer,
- ``read dfmf``: the reader (header checks, row permutation, S*V split) into a
  ``btf_factors`` dataset, against the anchor ``numpy.fromfile`` of the same
  bytes at known offsets (no checks, no permutation),
- ``decode full``: ``decode_dataset(...).compute()`` (dask, lazy) against the
  anchor: float32 numpy ``einsum`` of U S V plus the colour-model inverse,
- ``decode subset``: ``decode_factors`` of 4 directions x a 32 x 32 region
  from a store, against slicing the anchor's full reconstruction
  (which includes the full decode),
- and the largest relative difference of each result to the anchor.

Prints a markdown table and writes ``results/btf_io.json``.

    python benchmarks/btf_io.py --quick      # 16 x 16 directions, 32 x 32 texels
    python benchmarks/btf_io.py              # 40 x 40 directions, 128 x 128 texels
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
from _report import markdown_table, save  # noqa: E402


def make_factors(n_dirs: int, side: int, ranks: tuple[int, ...], seed: int = 0) -> Any:
    """A ``btf_factors`` dataset with orthonormal factors (float16 U, float32 V)."""
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.schemas import btf_factors

    rng = np.random.default_rng(seed)
    rows, cols, k = n_dirs * n_dirs, side * side, max(ranks)
    U = np.zeros((3, rows, k), np.float32)
    V = np.zeros((3, k, side, side), np.float32)
    S = np.zeros((3, k), np.float32)
    for g, r in enumerate(ranks):
        U[g, :, :r] = np.linalg.qr(rng.normal(size=(rows, r)))[0]
        V[g, :r] = np.linalg.qr(rng.normal(size=(cols, r)))[0].T.reshape(r, side, side)
        S[g, :r] = 50.0 * np.exp(-np.arange(r) / 8.0) * (1.0 if g == 0 else 0.05)
    theta = np.linspace(0, 1.3, n_dirs)
    phi = np.linspace(-3.0, 3.0, n_dirs)
    model = get_color_model("yuv_log")
    return btf_factors.from_numpy(
        U.astype(np.float16),
        S,
        V,
        theta,
        phi,
        theta,
        phi,
        rank=np.array(ranks),
        color_space=model.color_space,
        color_model=model.config(),
        sampling="benchmark",
    )


def anchor_read(path: Path, ds: Any) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``numpy.fromfile`` of the U and S*V blocks at offsets computed from the sizes."""
    n_l, n_v = ds.sizes["light"], ds.sizes["view"]
    cols = ds.sizes["y"] * ds.sizes["x"]
    ranks = [int(r) for r in ds["rank"].values]
    size = path.stat().st_size
    tail = sum(13 + 2 * (r + n_l * n_v * r + cols * r) for r in ranks)
    offset = size - tail
    us, svs = [], []
    with open(path, "rb") as fh:
        for r in ranks:
            fh.seek(offset + 13 + 2 * r)
            us.append(np.fromfile(fh, "<f2", n_l * n_v * r).reshape(n_l * n_v, r))
            svs.append(np.fromfile(fh, "<f2", cols * r).reshape(cols, r))
            offset += 13 + 2 * (r + n_l * n_v * r + cols * r)
    return us, svs


def anchor_decode(ds: Any) -> np.ndarray:
    """Plain numpy: per group einsum in float32, concatenate, undo the colour model."""
    from cgstore.formats.color_models import color_model_from_config

    n_l, n_v, h, w = ds.sizes["light"], ds.sizes["view"], ds.sizes["y"], ds.sizes["x"]
    parts = []
    for g, r in enumerate(ds["rank"].values):
        r = int(r)
        us = ds["U"].values[g, :, :r].astype(np.float32) * ds["S"].values[g, :r]
        b = us @ ds["V"].values[g, :r].reshape(r, -1).astype(np.float32)
        parts.append(b.reshape(n_l, n_v, 1, h, w))
    coded = np.concatenate(parts, axis=2)
    model = color_model_from_config(ds.attrs["color_model"])
    return model.decode(coded, axis=2)


def timed(fn: Any, repeat: int) -> tuple[float, Any]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv: list[str] | None = None) -> int:
    from cgstore.formats.btf_decode import decode_dataset, decode_factors
    from cgstore.formats.readers.ubo2014 import read_ubo2014, write_ubo2014
    from cgstore.formats.store import write_datasets

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small size (seconds)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    n_dirs, side, ranks = (16, 32, (16, 8, 8)) if args.quick else (40, 128, (64, 32, 32))

    ds = make_factors(n_dirs, side, ranks)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.btf"

        def write() -> None:
            write_ubo2014(path, {"x": ds}, overwrite=True)

        t_write, _ = timed(write, args.repeat)
        mb = path.stat().st_size / 2**20
        rows.append({"step": "write dfmf", "method": "cgstore", "s": t_write, "MB/s": mb / t_write})

        t_read, factors = timed(lambda: read_ubo2014(path)["btf/bench"], args.repeat)
        t_anchor_read, (us, svs) = timed(lambda: anchor_read(path, ds), args.repeat)
        k0 = ranks[0]
        u_bonn = factors["U"].values[0, :, :k0].reshape(n_dirs, n_dirs, k0).transpose(1, 0, 2)
        err_read = float(np.abs(u_bonn.reshape(-1, k0) - us[0]).max())
        rows.append({"step": "read dfmf", "method": "cgstore", "s": t_read, "MB/s": mb / t_read})
        rows.append(
            {
                "step": "read dfmf",
                "method": "numpy fromfile (anchor)",
                "s": t_anchor_read,
                "MB/s": mb / t_anchor_read,
                "max_abs_diff": err_read,
            }
        )

        t_anchor, full = timed(lambda: anchor_decode(factors), args.repeat)
        out_mb = full.astype(np.float32).nbytes / 2**20
        t_dec, dec = timed(lambda: decode_dataset(factors).reflectance.values, args.repeat)
        rel = float(np.abs(dec - full).max() / np.abs(full).max())
        rows.append(
            {"step": "decode full", "method": "cgstore dask", "s": t_dec, "MB/s": out_mb / t_dec}
        )
        rows[-1]["max_rel_diff"] = rel
        rows.append(
            {
                "step": "decode full",
                "method": "numpy einsum (anchor)",
                "s": t_anchor,
                "MB/s": out_mb / t_anchor,
            }
        )

        store = Path(tmp) / "bench.h5"
        write_datasets(store, {"btf/bench": factors}, chunks={"y": 32, "x": 32})
        lights, views, region = [0, 3, 5, 9], [2], (0, 32, 0, 32)

        def subset() -> np.ndarray:
            return decode_factors(store, "btf/bench", lights=lights, views=views, region=region)

        t_sub, sub = timed(subset, args.repeat)
        ref = full[lights][:, views, :, :32, :32]
        rows.append(
            {
                "step": "decode subset (4 dirs, 32x32)",
                "method": "cgstore decode_factors",
                "s": t_sub,
                "max_rel_diff": float(np.abs(sub - ref).max() / np.abs(ref).max()),
            }
        )
        rows.append(
            {
                "step": "decode subset (4 dirs, 32x32)",
                "method": "numpy full decode + slice (anchor)",
                "s": t_anchor,
            }
        )
    columns = ["step", "method", "s", "MB/s", "max_rel_diff", "max_abs_diff"]
    print(f"DFMF {n_dirs}x{n_dirs} directions, {side}x{side} texels, ranks {ranks}, {mb:.1f} MB")
    print(markdown_table(rows, columns))
    out = save(
        "btf_io",
        {
            "size": {"directions": n_dirs, "side": side, "ranks": ranks, "file_mb": mb},
            "rows": rows,
        },
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

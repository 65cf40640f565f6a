"""Write/read throughput of the cgstore store beside raw h5py and xarray's h5netcdf writer.

A BTF-shaped float32 variable (light, view, channel, y, x), ~1 GiB by default,
is written and read back for three chunk shapes (image tiles, BTF-matrix
column blocks, a mixed block) and three filters (none, gzip:1+shuffle, lzf).
In the same run, with the same chunks and filter: raw ``h5py``
(``create_dataset`` + one assignment, then ``fsync`` as cgstore's atomic
write does) and ``xarray.Dataset.to_netcdf(engine="h5netcdf")`` (also synced).
Reads: cgstore's block iterator (one pass), the cgstore xarray backend, and
raw h5py. Prints a markdown table of MB/s and ratios to raw h5py and writes
``results/store_io.json``. Target: cgstore within 10% of raw h5py.

    python benchmarks/store_io.py            # ~1 GiB
    python benchmarks/store_io.py --quick    # 64 MiB
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import markdown_table, save  # noqa: E402

CHUNKS = {
    "image 1x1x3x128x128": {"light": 1, "view": 1, "y": 128, "x": 128},
    "column 32x32x3x8x8": {"light": 32, "view": 32, "y": 8, "x": 8},
    "mixed 4x4x3x32x32": {"light": 4, "view": 4, "y": 32, "x": 32},
}
FILTERS = ["none", "gzip:1", "lzf"]


def make_data(size_mb: int, seed: int = 0) -> np.ndarray:
    """A compressible BTF-like field: smooth angular lobes x texture + small noise."""
    n_dir = 32
    side = int(np.sqrt(size_mb * 2**20 / (4 * 3 * n_dir * n_dir)))
    side = max(128, side - side % 128)  # whole chunks along y and x for every chunk shape
    rng = np.random.default_rng(seed)
    lobe = np.exp(-np.linspace(0, 3, n_dir))[:, None] * np.exp(-np.linspace(0, 2, n_dir))[None]
    yy, xx = np.mgrid[0:side, 0:side] / side
    tex = 0.5 + 0.4 * np.sin(12 * xx + 3 * np.sin(7 * yy))
    out = np.empty((n_dir, n_dir, 3, side, side), np.float32)
    for c in range(3):
        out[:, :, c] = (lobe[:, :, None, None] * tex[None, None] * (0.6 + 0.2 * c)).astype(
            np.float32
        )
    out += rng.normal(0, 1e-3, size=out.shape).astype(np.float32)
    return out


def _btf(data: np.ndarray):
    from cgstore.formats.schemas import btf

    n = data.shape[0]
    th = np.linspace(0, 1.4, n)
    return btf.from_numpy(data, th, np.zeros(n), th, np.zeros(n), sampling="benchmark")


def _fsync(path: Path) -> None:
    """Flush a file to disk: cgstore's atomic writes do, so the anchors do too."""
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


REPEAT = 2


def _timed(fn) -> float:
    """Best of ``REPEAT`` runs (the machine may be shared; the minimum is the least disturbed)."""
    best = float("inf")
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(size_mb: int, folder: Path) -> list[dict]:
    import h5py
    import xarray as xr
    from cgstore.formats import store
    from cgstore.formats.blocks import iter_blocks
    from cgstore.formats.compression import Compression, chunk_shape

    data = make_data(size_mb)
    mb = data.nbytes / 2**20
    ds = _btf(data)
    dims = ("light", "view", "channel", "y", "x")
    rows = []
    for chunk_name, chunks in CHUNKS.items():
        cshape = chunk_shape(dims, data.shape, {}, chunks)
        for filt in FILTERS:
            opts = Compression.parse(filt).h5py_options()
            p_raw, p_cg, p_xr = (folder / f"{k}.h5" for k in ("raw", "cg", "xr"))

            def write_raw(p_raw=p_raw, cshape=cshape, opts=opts):
                p_raw.unlink(missing_ok=True)
                with h5py.File(p_raw, "w") as f:
                    f.create_dataset("reflectance", data=data, chunks=cshape, **opts)
                _fsync(p_raw)

            def write_cg(p_cg=p_cg, chunks=chunks, filt=filt):
                p_cg.unlink(missing_ok=True)
                store.write_datasets(p_cg, {"btf/b": ds}, chunks=chunks, compression=filt)

            enc = {"chunksizes": cshape}
            if filt == "gzip:1":
                enc.update(zlib=True, complevel=1, shuffle=True)
            elif filt == "lzf":
                enc.update(compression="lzf", shuffle=True)

            def write_xr(p_xr=p_xr, enc=enc, filt=filt):
                p_xr.unlink(missing_ok=True)
                ds.to_netcdf(
                    p_xr,
                    engine="h5netcdf",
                    group="btf/b",
                    encoding={"reflectance": enc},
                    invalid_netcdf=filt == "lzf",
                )

            t_raw, t_cg, t_xr = _timed(write_raw), _timed(write_cg), _timed(write_xr)

            def read_raw(p_raw=p_raw):
                with h5py.File(p_raw) as f:
                    f["reflectance"][...]

            def read_blocks(p_cg=p_cg):
                for _ in iter_blocks(p_cg, "btf/b", "reflectance", "light"):
                    pass

            def read_xarray(p_cg=p_cg):
                with xr.open_dataset(p_cg, group="btf/b", engine="cgstore") as d:
                    d.reflectance.values  # noqa: B018

            r_raw, r_blocks, r_xr = _timed(read_raw), _timed(read_blocks), _timed(read_xarray)
            ratio = data.nbytes / max(os.path.getsize(p_cg), 1)
            rows.append(
                {
                    "chunks": chunk_name,
                    "filter": filt,
                    "ratio": round(ratio, 2),
                    "write raw MB/s": mb / t_raw,
                    "write cgstore MB/s": mb / t_cg,
                    "write xarray MB/s": mb / t_xr,
                    "write cgstore/raw": t_raw / t_cg,
                    "read raw MB/s": mb / r_raw,
                    "read blocks MB/s": mb / r_blocks,
                    "read cgstore-xarray MB/s": mb / r_xr,
                    "read blocks/raw": r_raw / r_blocks,
                }
            )
            print(f"  {chunk_name:22s} {filt:7s} done", file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size-mb", type=int, default=1024)
    parser.add_argument("--quick", action="store_true", help="64 MiB instead of --size-mb")
    parser.add_argument("--dir", default=None, help="scratch folder (default: a temp dir)")
    parser.add_argument("--repeat", type=int, default=2, help="best of N runs per measurement")
    args = parser.parse_args(argv)
    global REPEAT
    REPEAT = max(1, args.repeat)
    size = 64 if args.quick else args.size_mb
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        rows = run(size, Path(tmp))
    cols = list(rows[0])
    print(f"\nstore_io: {size} MiB float32 BTF variable (ratios > 1 mean cgstore is faster)\n")
    print(markdown_table(rows, cols))
    worst = min(min(r["write cgstore/raw"] for r in rows), min(r["read blocks/raw"] for r in rows))
    print(f"\nworst cgstore/raw throughput ratio: {worst:.3f} (target >= 0.90)")
    path = save("store_io", {"size_mb": size, "rows": rows, "worst_ratio": worst})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()

"""Write/read throughput of the cgstore store beside raw h5py and xarray, and the cost of an update.

Part 1, throughput. A BTF-shaped float32 variable (light, view, channel, y, x),
~1 GiB by default, is written and read back for three chunk shapes (image
tiles, BTF-matrix column blocks, a mixed block) and three filters (none,
gzip:1+shuffle, lzf). In the same run, with the same chunks and filter:
raw ``h5py`` (``create_dataset`` + one assignment) and
``xarray.Dataset.to_netcdf(engine="h5netcdf")``; every writer's file is
fsynced before its clock stops (cgstore's atomic write fsyncs its file
itself; the two anchors are fsynced by this script), so all three pay for
the same disk writes. Reads: cgstore's block iterator (one pass), the
cgstore xarray backend, and raw h5py. Each measurement is the best of
``--repeat`` runs, the candidates interleaved in every round so a change in
the machine's load hits all of them; wall and CPU seconds and the load are
reported. Target: cgstore within 10% of raw h5py writing, 5% reading.

Part 2, an update. A store of ``--store-mb`` (default 5 GiB, uncompressed)
gets one more ``--add-mb`` (100 MiB) dataset: on a copy of the file (the
``method="copy"`` update, what every update did before) and in place
(``method="in_place"``, the default: staged under a hidden group, journaled,
published by moving links), then the added group is replaced in place (the
space it frees stays in the file: reported). Time (wall, CPU), bytes written
by the process (``/proc/self/io`` ``write_bytes``, after the update's own
fsync) and the file's growth. Target: in place proportional to the dataset.
The store is built under ``--dir`` (default: the system temp folder) and
deleted at the end.

    python benchmarks/store_io.py            # 1 GiB; 5 GiB store + 100 MiB
    python benchmarks/store_io.py --quick    # 64 MiB; 500 MiB store + 20 MiB
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import RESULTS, bench_lock, markdown_table, measured, save  # noqa: E402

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


REPEAT = 3


def _interleaved(fns: dict[str, object]) -> dict[str, dict[str, float]]:
    """Best-of-``REPEAT`` wall time of each function (and the CPU seconds of that run).

    Every round runs every candidate once, so a load change hits them all.
    """
    best: dict[str, dict[str, float]] = {}
    for _ in range(REPEAT):
        for name, fn in fns.items():
            with measured() as m:
                fn()
            if name not in best or m.wall_s < best[name]["wall_s"]:
                best[name] = {"wall_s": m.wall_s, "cpu_s": m.cpu_s, "load": m.load_end[0]}
    return best


def run(size_mb: int, folder: Path) -> list[dict]:
    import h5py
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
                _fsync(p_xr)

            w = _interleaved({"raw": write_raw, "cgstore": write_cg, "xarray": write_xr})
            _check_same_layout(p_raw, p_cg, p_xr, cshape, opts)

            def read_raw(p_raw=p_raw):
                with h5py.File(p_raw) as f:
                    f["reflectance"][...]

            def read_blocks(p_cg=p_cg):
                for _ in iter_blocks(p_cg, "btf/b", "reflectance", "light"):
                    pass

            def read_xarray(p_cg=p_cg):
                import xarray as xr

                with xr.open_dataset(p_cg, group="btf/b", engine="cgstore") as d:
                    d.reflectance.values  # noqa: B018

            r = _interleaved({"raw": read_raw, "blocks": read_blocks, "xarray": read_xarray})
            ratio = data.nbytes / max(os.path.getsize(p_cg), 1)
            rows.append(
                {
                    "chunks": chunk_name,
                    "filter": filt,
                    "ratio": round(ratio, 2),
                    "write raw MB/s": mb / w["raw"]["wall_s"],
                    "write cgstore MB/s": mb / w["cgstore"]["wall_s"],
                    "write xarray MB/s": mb / w["xarray"]["wall_s"],
                    "write raw CPU-s": w["raw"]["cpu_s"],
                    "write cgstore CPU-s": w["cgstore"]["cpu_s"],
                    "write cgstore/raw": w["raw"]["wall_s"] / w["cgstore"]["wall_s"],
                    "write CPU cgstore/raw": w["raw"]["cpu_s"] / max(w["cgstore"]["cpu_s"], 1e-9),
                    "read raw MB/s": mb / r["raw"]["wall_s"],
                    "read blocks MB/s": mb / r["blocks"]["wall_s"],
                    "read cgstore-xarray MB/s": mb / r["xarray"]["wall_s"],
                    "read raw CPU-s": r["raw"]["cpu_s"],
                    "read blocks CPU-s": r["blocks"]["cpu_s"],
                    "read blocks/raw": r["raw"]["wall_s"] / r["blocks"]["wall_s"],
                    "load": round(max(v["load"] for v in (*w.values(), *r.values())), 2),
                }
            )
            print(f"  {chunk_name:22s} {filt:7s} done", file=sys.stderr)
    return rows


def _check_same_layout(p_raw: Path, p_cg: Path, p_xr: Path, cshape, opts) -> None:
    """The three writers wrote the same chunks with the same filter (the stated setup)."""
    import h5py

    found = []
    for path, name in (
        (p_raw, "reflectance"),
        (p_cg, "btf/b/reflectance"),
        (p_xr, "btf/b/reflectance"),
    ):
        with h5py.File(path) as f:
            d = f[name]
            found.append((d.chunks, d.compression, bool(d.shuffle)))
    expected = (tuple(cshape), opts.get("compression"), bool(opts.get("shuffle", False)))
    if any(f != expected for f in found):
        raise SystemExit(f"the writers did not write the stated layout {expected}: {found}")


# --------------------------------------------------------------------------- part 2: updates


def _written_bytes() -> int:
    """Bytes this process has caused to be written to storage (``/proc/self/io``)."""
    try:
        for line in Path("/proc/self/io").read_text().splitlines():
            if line.startswith("write_bytes:"):
                return int(line.split()[1])
    except OSError:
        pass
    return -1


def _filler(n_mb: int, seed: int):
    """An uncompressed BTF dataset of ``n_mb`` MiB (cheap deterministic values)."""
    n_dir = 16
    side = 128
    n_light = max(1, round(n_mb * 2**20 / (4 * 3 * n_dir * side * side)))
    values = np.empty((n_light, n_dir, 3, side, side), np.float32)
    values[...] = (np.arange(side, dtype=np.float32) + seed)[None, None, None, None, :]
    from cgstore.formats.schemas import btf

    th_l = np.linspace(0, 1.4, n_light)
    th_v = np.linspace(0, 1.4, n_dir)
    return btf.from_numpy(values, th_l, np.zeros(n_light), th_v, np.zeros(n_dir), sampling="bench")


def run_update(store_mb: int, add_mb: int, folder: Path) -> list[dict]:
    from cgstore.formats import inplace, store

    path = folder / "big.h5"
    part_mb = min(512, store_mb)
    n_parts = max(1, round(store_mb / part_mb))
    print(f"  building a {n_parts * part_mb} MiB store ...", file=sys.stderr)
    store.write_datasets(
        path,
        ((f"btf/part{i:02d}", _filler(part_mb, i)) for i in range(n_parts)),
        compression="none",
    )
    added = _filler(add_mb, 99)
    add_bytes = int(added.reflectance.nbytes)
    rows = []
    steps = [
        ("add, copy (before)", "btf/add_copy", "copy", "fail"),
        ("add, in place (after)", "btf/add_inplace", "in_place", "fail"),
        ("replace, in place", "btf/add_inplace", "in_place", "replace_group"),
    ]
    for label, group, method, if_exists in steps:
        size0, w0 = path.stat().st_size, _written_bytes()
        with measured() as m:
            with store.update(path, method=method) as st:
                st.write_dataset(
                    group, added, compression="none", replace=if_exists == "replace_group"
                )
        size1, w1 = path.stat().st_size, _written_bytes()
        report = inplace.storage_report(path)
        rows.append(
            {
                "update": label,
                "store MiB": size0 / 2**20,
                "dataset MiB": add_bytes / 2**20,
                "wall s": m.wall_s,
                "CPU s": m.cpu_s,
                "written MiB": (w1 - w0) / 2**20 if w0 >= 0 else float("nan"),
                "written / dataset": (w1 - w0) / add_bytes if w0 >= 0 else float("nan"),
                "file growth MiB": (size1 - size0) / 2**20,
                "wasted MiB": report.wasted_bytes / 2**20,
                "load": round(m.load_end[0], 2),
            }
        )
        print(f"  {label} done", file=sys.stderr)
    path.unlink()
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size-mb", type=int, default=1024)
    parser.add_argument("--store-mb", type=int, default=5120, help="store size of part 2")
    parser.add_argument("--add-mb", type=int, default=100, help="dataset added in part 2")
    parser.add_argument("--quick", action="store_true", help="64 MiB; 500 MiB store + 20 MiB")
    parser.add_argument("--dir", default=None, help="scratch folder (default: a temp dir)")
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs per measurement")
    parser.add_argument("--only", choices=("throughput", "update"), default=None)
    args = parser.parse_args(argv)
    global REPEAT
    REPEAT = max(1, args.repeat)
    size = 64 if args.quick else args.size_mb
    store_mb, add_mb = (500, 20) if args.quick else (args.store_mb, args.add_mb)
    payload: dict = {"size_mb": size, "store_mb": store_mb, "add_mb": add_mb}
    tables = []
    with bench_lock(), tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        if args.only != "update":
            rows = run(size, Path(tmp))
            cols = list(rows[0])
            print(f"\nstore_io: {size} MiB float32 BTF variable (ratios > 1: cgstore faster)\n")
            tables.append(markdown_table(rows, cols))
            print(tables[-1])
            worst_w = min(r["write cgstore/raw"] for r in rows)
            worst_r = min(r["read blocks/raw"] for r in rows)
            print(f"\nworst write cgstore/raw: {worst_w:.3f} (target >= 0.90)")
            print(f"worst read blocks/raw: {worst_r:.3f} (target >= 0.95)")
            payload.update(rows=rows, worst_write_ratio=worst_w, worst_read_ratio=worst_r)
        if args.only != "throughput":
            urows = run_update(store_mb, add_mb, Path(tmp))
            print(f"\nstore_io: add a {add_mb} MiB dataset to a {store_mb} MiB store\n")
            tables.append(markdown_table(urows, list(urows[0])))
            print(tables[-1])
            payload["update_rows"] = urows
    name = "store_io_quick" if args.quick else "store_io"
    path = save(name, payload)
    (RESULTS / f"{name}.md").write_text("\n\n".join(tables) + "\n")
    print(f"wrote {path} and {name}.md")


if __name__ == "__main__":
    main()

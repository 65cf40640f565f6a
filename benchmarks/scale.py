"""Stores beyond one file and one machine: EM-PCA and index queries from HDF5, Zarr and S3.

The same stored BTF (the luminance of a generated stone BTF, written by
``btf_compression.make_data``: column chunks, no compression) is read by
streaming EM-PCA at rank k = 128 (``cache_bytes=0``: every pass reads the
store, so the storage is what is measured) from

- the HDF5 store, in-process (the anchor);
- a local Zarr v3 copy (``cgstore convert --chunks`` with the HDF5 store's chunks, no
  compression), in-process
  (target: within 1.2x of HDF5);
- the HDF5 store with a 2-worker ``LocalCluster`` (processes): the anchor of
  the cluster rows;
- the Zarr copy on a local S3-compatible server (``moto_server`` on 127.0.0.1,
  a subprocess) with the same 2-worker cluster, whose workers open the store
  by URL (a ``StoreURL`` carrying its options), no shared disk assumed.

Per run: wall and CPU seconds (the workers' CPU read from the workers), the
relative error ``||B - U U^T B||_F / ||B||_F`` (all runs must agree with the
anchor to 1e-6), bytes read (HDF5: ``rchar`` of the reading processes; Zarr:
bytes served by cgstore's Zarr store, compressed), and peak RSS per process
(in-process: the benchmark's own sampled peak above its baseline; cluster:
``ru_maxrss`` of each worker, a lifetime peak: the two cluster runs share the
workers, so the second one's peak includes the first's). Then an exact top-10
query (``search_store``, 8 queries) over a GIST descriptor index from HDF5, local
Zarr and Zarr on S3.

Sizes: ``--quick`` (seconds): UBO2003 81 x 81 directions, 16 x 16 texels
(6561 x 256) and 2000 descriptors; default (a few minutes): 81 x 81, 32 x 32
(6561 x 1024, 27 MB) and 20 000 descriptors; ``--full`` (the issue's size):
Dome I 151 x 151, 128 x 128 (22801 x 16384, 1.5 GB) and 100 000 descriptors.
Holds the benchmark lock; writes ``results/scale.json`` and ``.md``.

    python benchmarks/scale.py --quick
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _memory import PeakRSS, rss_mb  # noqa: E402
from _report import RESULTS, bench_lock, markdown_table, measured, save  # noqa: E402
from btf_compression import GROUP, make_data  # noqa: E402

RANK = 128
SIZES = {  # (quick flag of make_data, texels per side, descriptors)
    "quick": (True, 16, 2_000),
    "default": (True, 32, 20_000),
    "full": (False, 128, 100_000),
}


def _rchar() -> int:
    """Bytes this process passed to read(2) and friends (``/proc/self/io``)."""
    try:
        with open("/proc/self/io") as fh:
            return int(next(ln for ln in fh if ln.startswith("rchar")).split()[1])
    except (OSError, StopIteration):
        return 0


def _zarr_bytes() -> int:
    from cgstore.formats.zarr_read import READ_STATS

    return int(READ_STATS["bytes"])


def _worker_stats() -> dict[str, float]:
    """In a worker: CPU seconds, bytes read (files and Zarr) and peak RSS so far."""
    use = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "cpu_s": use.ru_utime + use.ru_stime,
        "rchar": _rchar(),
        "zarr_bytes": _zarr_bytes(),
        "maxrss_mb": use.ru_maxrss / 1024.0,
    }


@contextlib.contextmanager
def moto_server() -> Any:
    """``moto_server`` on a free 127.0.0.1 port with a bucket; yields its fsspec options."""
    import socket

    import boto3

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exe = Path(sys.executable).with_name("moto_server")
    proc = subprocess.Popen(
        [str(exe), "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    endpoint = f"http://127.0.0.1:{port}"
    try:
        for _ in range(600):
            try:
                urllib.request.urlopen(endpoint + "/moto-api/", timeout=2).close()
                break
            except OSError:
                time.sleep(0.1)
        keys = {"aws_access_key_id": "bench", "aws_secret_access_key": "bench"}
        s3 = boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1", **keys)
        s3.create_bucket(Bucket="bench")
        yield {
            "key": "bench",
            "secret": "bench",
            "client_kwargs": {"endpoint_url": endpoint, "region_name": "us-east-1"},
        }
    finally:
        proc.kill()
        proc.wait(timeout=30)


def _empca(path: Any, scheduler: Any = None) -> Any:
    from cgstore.btfstore.factorize.empca import empca
    from cgstore.btfstore.factorize.matrix import BTFMatrix

    matrix = BTFMatrix(path, GROUP)
    return empca(matrix, RANK, scheduler=scheduler, cache_bytes=0, seed=0)


def _warm() -> None:
    """In a worker: import what a fit reads with, so imports do not count as bytes read."""
    import cgstore.btfstore.factorize.empca  # noqa: F401
    import cgstore.formats.zarr_read  # noqa: F401
    import h5py  # noqa: F401
    import s3fs  # noqa: F401


def _read_bytes(path: Any, stats: dict[str, float]) -> float:
    """Bytes read from the store: Zarr's own count for Zarr, ``rchar`` for HDF5 files."""
    from cgstore.formats.storage import is_zarr

    return stats["zarr_bytes"] if is_zarr(path) else stats["rchar"]


def run_empca(label: str, path: Any, client: Any = None) -> dict[str, Any]:
    """One EM-PCA fit, measured (the cluster's workers report their own counters)."""
    if client is not None:
        client.run(_warm)
    before = client.run(_worker_stats) if client is not None else None
    own = _worker_stats()
    base = rss_mb()
    with measured() as m, PeakRSS() as peak:
        result = _empca(path, client)
    row = {
        "run": label,
        "wall_s": m.wall_s,
        "cpu_s": m.cpu_s,
        "passes": int(result.passes),
        "rel_error": float(result.relative_error),
        "read_mb": (_read_bytes(path, _worker_stats()) - _read_bytes(path, own)) / 2**20,
        "peak_mb": peak.peak - base,
        "load": round(m.load_end[0], 2),
    }
    if client is not None:
        after = client.run(_worker_stats)
        assert len(after) == 2, f"{label}: expected 2 workers, found {len(after)}"
        cpu = {w: after[w]["cpu_s"] - before[w]["cpu_s"] for w in after}
        read = {w: _read_bytes(path, after[w]) - _read_bytes(path, before[w]) for w in after}
        assert all(v > 0 for v in cpu.values()), f"{label}: a worker did no work"
        row["cpu_s"] += sum(cpu.values())
        row["read_mb"] += sum(read.values()) / 2**20
        row["peak_mb"] = max(a["maxrss_mb"] for a in after.values())  # per worker, absolute
        row["worker_rss_before_mb"] = max(b["maxrss_mb"] for b in before.values())
    return row


def run_queries(paths: dict[str, Any], n_images: int) -> list[dict[str, Any]]:
    """Exact top-10 search of 8 GIST queries from each storage (same answer checked)."""
    from cgstore.retrieval.search import search_store

    rng = np.random.default_rng(1)
    queries = rng.random((8, 64, 4, 8)).astype(np.float32)
    rows, first = [], None
    for label, path in paths.items():
        own = _worker_stats()
        with measured() as m:
            top = search_store(
                path, "descriptors/bench", "gist", queries, metric="sqeuclidean", k=10
            )
        if first is None:
            first = top
        assert np.array_equal(top.indices, first.indices), f"{label}: another answer"
        rows.append(
            {
                "run": f"query {n_images} descriptors, {label}",
                "wall_s": m.wall_s,
                "cpu_s": m.cpu_s,
                "read_mb": (_read_bytes(path, _worker_stats()) - _read_bytes(path, own)) / 2**20,
                "load": round(m.load_end[0], 2),
            }
        )
    return rows


def _descriptors(n: int) -> Any:
    from cgstore.formats.schemas import descriptors

    rng = np.random.default_rng(0)
    return descriptors.from_numpy(
        np.array(["a", "b", "c"])[np.arange(n) % 3],
        np.array(["photo"] * n),
        [f"bench/{i:06d}.png" for i in range(n)],
        ["0" * 64] * n,
        parameters={"note": "random GIST for benchmarks/scale.py"},
        image_size=200,
        gist=rng.random((n, 64, 4, 8)).astype(np.float32),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="seconds: a tiny BTF and index")
    size.add_argument("--full", action="store_true", help="the issue's 1.5 GB BTF, 100k images")
    args = parser.parse_args(argv)
    name = "quick" if args.quick else "full" if args.full else "default"
    quick_dirs, side, n_images = SIZES[name]

    from cgstore.formats import convert, store
    from cgstore.formats.blocks import variable_info
    from cgstore.formats.storage import StoreURL
    from distributed import Client, LocalCluster

    rows: list[dict[str, Any]] = []
    with bench_lock(), tempfile.TemporaryDirectory() as tmp, moto_server() as options:
        folder = Path(tmp)
        h5, zs = folder / "btf.h5", folder / "btf.zarr"
        make_data(h5, quick=quick_dirs, size=side)
        info = variable_info(h5, GROUP, "reflectance")  # the copies keep the column chunks
        same = dict(zip(info["dims"], info["chunks"], strict=True))
        with measured() as m:
            convert.convert(h5, zs, compression="none", chunks=same)
        rows.append({"run": "convert HDF5 -> local Zarr", "wall_s": m.wall_s, "cpu_s": m.cpu_s})
        url = StoreURL("s3://bench/btf.zarr", options)
        with measured() as m:
            convert.convert(h5, url, compression="none", chunks=same)
        rows.append({"run": "convert HDF5 -> Zarr on S3", "wall_s": m.wall_s, "cpu_s": m.cpu_s})
        rows.append(run_empca("EM-PCA, HDF5, in-process (anchor)", h5))
        rows.append(run_empca("EM-PCA, local Zarr, in-process", zs))
        with (
            LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            rows.append(run_empca("EM-PCA, HDF5, 2-worker LocalCluster", h5, client))
            rows.append(run_empca("EM-PCA, Zarr on S3, 2-worker LocalCluster", url, client))
        anchor = rows[2]
        for row in rows[2:]:
            gap = abs(row["rel_error"] - anchor["rel_error"]) / max(anchor["rel_error"], 1e-300)
            assert gap < 1e-6, f"{row['run']}: error {row['rel_error']} != {anchor['rel_error']}"
            row["x_anchor"] = row["wall_s"] / anchor["wall_s"]
        desc = _descriptors(n_images)
        dh5, dzs = folder / "desc.h5", folder / "desc.zarr"
        store.write_dataset(dh5, "descriptors/bench", desc)
        convert.convert(dh5, dzs)
        durl = StoreURL("s3://bench/desc.zarr", options)
        convert.convert(dh5, durl)
        queries = run_queries({"HDF5": dh5, "local Zarr": dzs, "Zarr on S3": durl}, n_images)
        for row in queries:
            row["x_anchor"] = row["wall_s"] / queries[0]["wall_s"]
        rows += queries
        shape = store.open_dataset(h5, GROUP, decode=False).reflectance.shape
    columns = [
        "run",
        "wall_s",
        "cpu_s",
        "x_anchor",
        "passes",
        "rel_error",
        "read_mb",
        "peak_mb",
        "worker_rss_before_mb",
        "load",
    ]
    table = markdown_table(rows, columns)
    header = (
        f"EM-PCA k={RANK} (streamed, cache_bytes=0) on a {shape} float32 BTF "
        f"({name} size); peak_mb: in-process = sampled peak RSS above the baseline, "
        "cluster = ru_maxrss per worker (max of the 2; worker_rss_before_mb: before the fit)."
    )
    print(header + "\n\n" + table)
    save("scale", {"size": name, "rank": RANK, "shape": list(shape), "rows": rows})
    (RESULTS / "scale.md").write_text(header + "\n\n" + table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

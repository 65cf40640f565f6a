"""Shared output of the benchmarks: a markdown table on stdout, JSON and PNG in results/."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import resource
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict[str, Any]:
    """What the numbers were measured on, including the load average (1, 5, 15 min) now."""
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "git_commit": subprocess.run(
            ["git", "-C", str(RESULTS.parent), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
        ).stdout.strip()
        or "unknown",
    }


#: The lock every benchmark holds while it measures (one benchmark at a time on a machine).
LOCK_PATH = Path(os.environ.get("CGSTORE_BENCH_LOCK", "/tmp/cgstore-benchmark.lock"))


@contextlib.contextmanager
def bench_lock() -> Iterator[None]:
    """Hold the machine's benchmark lock (blocks until no other benchmark measures)."""
    import fcntl

    with open(LOCK_PATH, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _cpu_seconds() -> float:
    self_ = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return self_.ru_utime + self_.ru_stime + children.ru_utime + children.ru_stime


@dataclass
class Measured:
    """Wall and CPU seconds (this process and its waited-for children) of a ``with`` block."""

    wall_s: float = 0.0
    cpu_s: float = 0.0
    load_start: tuple[float, ...] = ()
    load_end: tuple[float, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {
            "wall_s": self.wall_s,
            "cpu_s": self.cpu_s,
            "load_start": list(self.load_start),
            "load_end": list(self.load_end),
        }


@contextlib.contextmanager
def measured() -> Iterator[Measured]:
    """Time a block: ``with measured() as m: ...`` then ``m.wall_s``, ``m.cpu_s``, loads."""
    m = Measured(load_start=os.getloadavg())
    t0, c0 = time.perf_counter(), _cpu_seconds()
    try:
        yield m
    finally:
        m.wall_s = time.perf_counter() - t0
        m.cpu_s = _cpu_seconds() - c0
        m.load_end = os.getloadavg()


def markdown_table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """Rows as a GitHub markdown table (floats to 4 significant digits)."""

    def fmt(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def save(name: str, payload: dict[str, Any]) -> Path:
    """Write ``results/<name>.json`` and return its path (``machine()`` added)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps({"machine": machine(), **payload}, indent=2, default=str))
    return path

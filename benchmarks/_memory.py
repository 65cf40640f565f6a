"""Memory of the benchmark process: current and peak resident set size, and a sampling timer."""

from __future__ import annotations

import os
import resource
import threading
import time


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far [MiB] (``ru_maxrss``, KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def rss_mb() -> float:
    """Current resident set size [MiB] (Linux ``/proc``; falls back to the peak)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return peak_rss_mb()


class PeakRSS:
    """Wall time [s] and peak RSS [MiB] of a block, the RSS sampled in a thread.

    ``with PeakRSS() as p: ...`` then ``p.peak`` (MiB) and ``p.seconds``.

    Parameters
    ----------
    interval_s
        Sampling period [s].
    """

    def __init__(self, interval_s: float = 0.005) -> None:
        self.peak = 0.0
        self.seconds = 0.0
        self._interval_s = interval_s
        self._stop = threading.Event()

    def _run(self) -> None:
        while not self._stop.wait(self._interval_s):
            self.peak = max(self.peak, rss_mb())

    def __enter__(self) -> PeakRSS:
        self.peak = rss_mb()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds = time.perf_counter() - self._t0
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, rss_mb())

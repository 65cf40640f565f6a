"""SPH convergence study: error against particle spacing at three resolutions, observed order.

Usage::

    python benchmarks/sph_convergence.py --quick   # coarse, ~30 s
    python benchmarks/sph_convergence.py           # ~2 minutes

Cases (from ``benchmarks/sph_validation.py``):

- hydrostatic column (2-D): max error of the settled, time-averaged pressure
  in 1 cm depth bins against ``rho g d``, relative to ``rho g H``;
- Gaussian heat pulse (2-D periodic): max ``|T - T_exact| / T0``;
- dam-break surge front (2-D): no exact solution, so the *self*-convergence of
  the front ``Z(T)`` at T = 1, 1.5, 2, 2.5, 3 (RMS change to the next finer
  resolution; the three-grid observed order is ``log2(e_coarse / e_fine)``),
  and beside it the deviation from the band of the two experiments at T = 2.

The observed order is the least-squares slope of log(error) against
log(spacing). Writes ``results/sph_convergence.json``, a markdown table on
stdout and ``results/sph_convergence.png`` (log-log, error vs spacing).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import sph_validation as V  # noqa: E402

FRONT_T = np.array([1.0, 1.5, 2.0, 2.5, 3.0])
L_DAM = 0.146


def observed_order(spacing, error) -> float:
    """Least-squares slope of log(error) against log(spacing) (NaN with < 2 positive errors).

    Examples
    --------
    >>> round(observed_order([0.04, 0.02, 0.01], [1.6e-3, 4e-4, 1e-4]), 6)
    2.0
    """
    h, e = np.asarray(spacing, float), np.asarray(error, float)
    ok = (h > 0) & (e > 0) & np.isfinite(e)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(h[ok]), np.log(e[ok]), 1)[0])


def hydrostatic_error(dx: float) -> float:
    zc, pm, ana = V.hydrostatic_profile(dx)
    deep = zc < 0.2 - 3 * V.HYDRO_BIN_M
    return float(np.abs(pm[deep] - ana[deep]).max() / (1000 * 9.81 * 0.2))


def heat_error(dx: float) -> float:
    return float(V.gaussian(dx, plot=False)["value"])


def front(resolution: int) -> np.ndarray:
    T, Z, _ = V.dam_front(resolution, t_end=FRONT_T[-1] + 0.05)
    return np.interp(FRONT_T, T, Z)


def study(quick: bool) -> list[dict]:
    rows = []
    cases = [
        (
            "hydrostatic column",
            hydrostatic_error,
            [0.01, 0.005, 0.0025],
        ),
        ("Gaussian heat pulse", heat_error, [0.08, 0.04, 0.02] if quick else [0.04, 0.02, 0.01]),
    ]
    for name, fn, spacings in cases:
        errs, cpu = [], []
        for dx in spacings:
            c0 = time.process_time()
            errs.append(fn(dx))
            cpu.append(time.process_time() - c0)
        order = observed_order(spacings, errs)
        for dx, e, c in zip(spacings, errs, cpu, strict=True):
            rows.append({"case": name, "spacing_m": dx, "error": e, "order": order, "cpu_s": c})
    res = [10, 20, 40] if not quick else [8, 16, 32]
    fronts, cpu = [], []
    for r in res:
        c0 = time.process_time()
        fronts.append(front(r))
        cpu.append(time.process_time() - c0)
    # change to the next finer resolution (RMS over the compared times)
    diffs = [float(np.sqrt(np.mean((fronts[k] - fronts[k + 1]) ** 2))) for k in range(2)]
    order = math.log2(diffs[0] / diffs[1]) if diffs[1] > 0 else float("inf")
    i2 = int(np.flatnonzero(FRONT_T == 2.0)[0])
    for k, r in enumerate(res):
        rows.append(
            {
                "case": "dam-break front (self-convergence)",
                "spacing_m": L_DAM / r,
                "error": diffs[k] if k < 2 else "",
                "order": order,
                "cpu_s": cpu[k],
                "front_Z_T2": float(fronts[k][i2]),
                "band_deviation_T2": float(
                    V.front_deviation(FRONT_T[i2 : i2 + 1], fronts[k][i2 : i2 + 1])[0]
                ),
                "front_Z": [round(float(z), 4) for z in fronts[k]],
            }
        )
    return rows


def plot(rows: list[dict], path: Path) -> None:
    plt = V._plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for name in dict.fromkeys(r["case"] for r in rows):
        pts = [(r["spacing_m"], r["error"]) for r in rows if r["case"] == name and r["error"] != ""]
        h, e = np.array(pts).T
        order = next(r["order"] for r in rows if r["case"] == name)
        ax.loglog(h, e, "o-", label=f"{name} (order {order:.2f})")
    ax.set(xlabel="particle spacing (m)", ylabel="error", title="SPH convergence")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


COLS = ["case", "spacing_m", "error", "order", "front_Z_T2", "band_deviation_T2", "cpu_s"]


def main(argv=None) -> int:
    from _report import RESULTS, bench_lock, markdown_table, measured, save

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarser resolutions (~30 s)")
    args = ap.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    V.RESULTS.mkdir(parents=True, exist_ok=True)
    with bench_lock(), measured() as m:  # its CPU use would disturb others' timings
        rows = study(args.quick)
    print(markdown_table(rows, COLS))
    name = "sph_convergence" + ("_quick" if args.quick else "")
    plot(rows, RESULTS / f"{name}.png")
    out = save(name, {"rows": rows, "measured": m.as_dict()})
    print(f"\nwrote {out} and {name}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""SPH validation report: the solver against closed forms and experiments, with plots.

Usage::

    python benchmarks/sph_validation.py --quick    # coarse, ~1 minute
    python benchmarks/sph_validation.py            # finer resolutions

Cases: Gaussian heat pulse (2-D periodic) vs the analytic solution; contact of
two semi-infinite bodies vs the erf solution and the effusivity-weighted
contact temperature; the 1-D two-phase Stefan problem vs Neumann's similarity
solution (lambda derived here); a resting water column vs hydrostatic
pressure; the dam-break surge front vs Koshizuka & Oka (1996) and Martin &
Moyce (1952). Prints a markdown table, writes ``results/sph_validation.json``
and one PNG per case.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
RESULTS = ROOT / "benchmarks" / "results"
DATA = ROOT / ".." / "shared" / "data" / "sph"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def gaussian(dx: float, plot: bool = True) -> dict:
    from cgstore.sims.sph.phase import resting_state
    from cgstore.sims.sph.solver import Solver, SolverSettings
    from cgstore.sims.sph.state import WATER, Materials

    L, s0, amp, base = 1.0, 0.08, 5.0, 20.0
    g = (np.arange(int(round(L / dx))) + 0.5) * dx
    X, Z = np.meshgrid(g, g, indexing="ij")
    x = np.zeros((X.size, 3))
    x[:, 0], x[:, 2] = X.ravel(), Z.ravel()
    r2 = (x[:, 0] - 0.5) ** 2 + (x[:, 2] - 0.5) ** 2
    mat = Materials.default()
    a = mat.diffusivity()[WATER]
    st = resting_state(
        x, np.full(len(x), WATER), base + amp * np.exp(-r2 / (2 * s0**2)), mat, dx, 2
    )
    sol = Solver(
        st,
        mat,
        SolverSettings(
            dim=2,
            spacing=dx,
            h_force=2 * dx,
            h_heat=2 * dx,
            gravity=(0, 0, 0),
            dynamics=False,
            box=(L, 0, L),
        ),
    )
    while sol.time < 1.5 * s0**2 / (2 * a):
        sol.step()
    s2 = s0**2 + 2 * a * sol.time
    ana = base + amp * (s0**2 / s2) * np.exp(-r2 / (2 * s2))
    err = float(np.abs(sol.state.temperature - ana).max() / amp)
    if not plot:
        return {"value": err, "steps": sol.step_count}
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    row = np.abs(x[:, 2] - g[len(g) // 2]) < dx / 2
    order = np.argsort(x[row, 0])
    ax.plot(x[row, 0][order], sol.state.temperature[row][order], "o", ms=3, label="SPH")
    ax.plot(x[row, 0][order], ana[row][order], "-", label="analytic")
    ax.set(xlabel="x (m)", ylabel="T (degC)", title=f"Gaussian pulse, t = {sol.time:.3g} s")
    ax.legend()
    fig.savefig(RESULTS / "sph_validation_gaussian.png", dpi=100)
    plt.close(fig)
    return {
        "case": "Gaussian heat pulse (2-D)",
        "resolution": f"dx={dx}",
        "metric": "max abs(T - T_exact) / T0",
        "value": err,
        "tolerance": 0.01,
        "steps": sol.step_count,
    }


def neumann_lambda(mat) -> float:
    from cgstore.sims.sph.state import ICE, WATER
    from scipy.optimize import brentq
    from scipy.special import erf, erfc

    kl, ks = mat.conductivity[WATER], mat.conductivity[ICE]
    cl, cs = mat.heat_capacity[WATER], mat.heat_capacity[ICE]
    rho, lat = mat.rest_density[WATER], mat.latent_heat
    nu = math.sqrt((kl / (rho * cl)) / (ks / (rho * cs)))
    stl, sts = cl * 10.0 / lat, cs * 10.0 / lat
    return brentq(
        lambda m: (
            stl / (math.exp(m * m) * erf(m))
            - sts / (nu * math.exp(nu * nu * m * m) * erfc(nu * m))
            - m * math.sqrt(math.pi)
        ),
        1e-4,
        2.0,
    )


def stefan(dx: float) -> dict:
    from cgstore.sims.sph.phase import resting_state
    from cgstore.sims.sph.solver import Solver, SolverSettings
    from cgstore.sims.sph.state import ICE, WATER, Materials

    mat = Materials.default()
    lam = neumann_lambda(mat)
    xs = np.r_[-(np.arange(4) + 0.5) * dx, (np.arange(int(0.15 / dx)) + 0.5) * dx]
    x = np.zeros((len(xs), 3))
    x[:, 0] = xs
    st = resting_state(
        x, np.where(xs < 0, WATER, ICE), np.where(xs < 0, 10.0, -10.0), mat, dx, 1, fixed=xs < 0
    )
    sol = Solver(
        st,
        mat,
        SolverSettings(
            dim=1, spacing=dx, h_force=2 * dx, h_heat=2 * dx, gravity=(0, 0, 0), dynamics=False
        ),
    )
    al = mat.diffusivity()[WATER]
    ts, ss = [], []
    for t_end in np.linspace(300, 3600, 12):
        while sol.time < t_end:
            sol.step()
        ts.append(sol.time)
        ss.append(float(np.clip(sol.state.e[xs > 0] / mat.latent_heat, 0, 1).sum() * dx))
    ts, ss = np.array(ts), np.array(ss)
    ana = 2 * lam * np.sqrt(al * ts)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(ts, ss * 1e3, "o", label="SPH (melted length)")
    ax.plot(ts, ana * 1e3, "-", label=f"Neumann, lambda={lam:.4f}")
    ax.set(xlabel="t (s)", ylabel="s(t) (mm)", title="Stefan problem, +10 degC on -10 degC ice")
    ax.legend()
    fig.savefig(RESULTS / "sph_validation_stefan.png", dpi=100)
    plt.close(fig)
    return {
        "case": "Stefan problem (1-D)",
        "resolution": f"dx={dx}",
        "metric": "abs(s / s_exact - 1) at 3600 s",
        "value": float(abs(ss[-1] / ana[-1] - 1)),
        "tolerance": 0.05,
        "lambda": lam,
        "steps": sol.step_count,
    }


#: Hydrostatic column: damped settling, then free, averaged over the last part (s).
HYDRO_SETTLE_S, HYDRO_FREE_S, HYDRO_AVERAGE_S = 0.5, 0.2, 0.1
#: Depth bins of the hydrostatic metric (m): the same physical points at every spacing.
HYDRO_BIN_M = 0.01


def hydrostatic_profile(dx: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bin centres z (m), time-averaged SPH pressure and rho g (H - z) (Pa) of the column.

    The lattice start carries no pressure, so the column first drops and rings
    (acoustic period 4 H / c = 0.04 s) with an amplitude of the full
    hydrostatic pressure, damped only by the artificial viscosity ~ h: measured
    at a fixed time, the error grew as the spacing was refined. Here the column
    settles first (damped pre-run of :data:`HYDRO_SETTLE_S`), runs free for
    :data:`HYDRO_FREE_S` and the pressure is averaged over its last
    :data:`HYDRO_AVERAGE_S` (several acoustic periods), in depth bins of
    :data:`HYDRO_BIN_M` (the same physical points at every spacing).
    """
    from cgstore.sims.sph.scene_library import water_column
    from cgstore.sims.sph.scenes import build_scene
    from cgstore.sims.sph.solver import Solver

    sc = water_column(dx)
    c = float(sc["materials"]["sound_speed"])
    dt = 0.4 * 2 * dx / c  # the acoustic limit at rest (the adaptive step it takes)
    sc["solver"]["settle_steps"] = int(math.ceil(HYDRO_SETTLE_S / dt))
    b = build_scene(sc)
    sol = Solver(b.state, b.materials, b.settings)
    nbin = int(round(0.2 / HYDRO_BIN_M))
    zc = (np.arange(nbin) + 0.5) * HYDRO_BIN_M
    acc, k = np.zeros(nbin), 0
    w = sol.state.phase == 1
    while sol.time < HYDRO_FREE_S:
        sol.step()  # p of this step: the positions it started from
        if sol.time > HYDRO_FREE_S - HYDRO_AVERAGE_S:
            z, p = sol.state.x[w, 2], sol.state.p[w]
            idx = np.clip((z / HYDRO_BIN_M).astype(int), 0, nbin - 1)
            acc += np.bincount(idx, p, nbin) / np.maximum(np.bincount(idx, None, nbin), 1)
            k += 1
    return zc, acc / max(k, 1), 1000 * 9.81 * (0.2 - zc)


def hydrostatic(dx: float) -> dict:
    zc, pm, ana = hydrostatic_profile(dx)
    deep = zc < 0.2 - 3 * HYDRO_BIN_M
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(pm, zc, "o", label="SPH (bin mean, time average)")
    ax.plot(ana, zc, "-", label="rho g (H - z)")
    ax.set(xlabel="p (Pa)", ylabel="z (m)", title="Resting water column")
    ax.legend()
    fig.savefig(RESULTS / "sph_validation_hydrostatic.png", dpi=100)
    plt.close(fig)
    err = float(np.abs(pm[deep] - ana[deep]).max() / (1000 * 9.81 * 0.2))
    return {
        "case": "Hydrostatic column (2-D)",
        "resolution": f"dx={dx}",
        "metric": f"max {HYDRO_BIN_M * 100:g} cm bin abs(p - rho g d) / (rho g H)",
        "value": err,
        "tolerance": 0.06,
    }


def _csv(name):
    rows = [ln for ln in (DATA / name).read_text().splitlines() if ln and ln[0] != "#"]
    return np.array([[float(v) for v in ln.split(",")] for ln in rows[1:]])


def _experiments() -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) of Koshizuka & Oka (1996) and Martin & Moyce (1952)."""
    return _csv("dambreak_koshizuka_oka_1996.csv"), _csv("dambreak_martin_moyce_1952.csv")


def front_deviation(t: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Relative distance of fronts ``z`` (in L) at times ``t`` (in sqrt(L / 2g)) from the
    band spanned by the two experiments (Martin & Moyce only where digitised); 0 inside."""
    ko, mm = _experiments()
    out = np.zeros(len(t))
    for i, (ti, zi) in enumerate(zip(t, z, strict=True)):
        refs = [np.interp(ti, ko[:, 0], ko[:, 1])]
        if mm[0, 0] <= ti <= mm[-1, 0]:
            refs.append(np.interp(ti, mm[:, 0], mm[:, 1]))
        out[i] = max(zi / max(refs) - 1, 1 - zi / min(refs), 0.0)
    return out


def dam_front(resolution: int, t_end: float = 3.2) -> tuple[np.ndarray, np.ndarray, int]:
    """Surge front Z = x / L against T = t sqrt(2 g / L) of the 2-D dam break (every 10
    steps) and the steps taken; ``resolution`` particles across the column width L."""
    from cgstore.sims.sph.scenes import build_scene, dam_break
    from cgstore.sims.sph.solver import Solver

    L = 0.146
    b = build_scene(dam_break(column_width_m=L, resolution=resolution, tank_widths=5.0))
    sol = Solver(b.state, b.materials, b.settings)
    k = math.sqrt(2 * 9.81 / L)
    T, Z = [0.0], [1.0]
    while sol.time * k < t_end:
        sol.step()
        if sol.step_count % 10 == 0:
            T.append(sol.time * k)
            Z.append(sol.state.x[sol.state.phase == 1, 0].max() / L)
    return np.array(T), np.array(Z), sol.step_count


def dam(resolution: int) -> dict:
    T, Z, steps = dam_front(resolution)
    ko, mm = _experiments()
    ts = np.r_[ko[ko[:, 0] > 0.3, 0], mm[mm[:, 0] < 3.2, 0]]
    devs = front_deviation(ts, np.interp(ts, T, Z))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(T, Z, "-", label=f"cgstore WCSPH, {resolution} across")
    ax.plot(ko[:, 0], ko[:, 1], "s", label="Koshizuka & Oka 1996")
    ax.plot(mm[:, 0], mm[:, 1], "^", label="Martin & Moyce 1952")
    ax.set(
        xlim=(0, 3.3),
        ylim=(0.9, 4.6),
        xlabel="T = t sqrt(2g/L)",
        ylabel="Z = x/L",
        title="Dam-break surge front",
    )
    ax.legend()
    fig.savefig(RESULTS / "sph_validation_dambreak.png", dpi=100)
    plt.close(fig)
    return {
        "case": "Dam-break front (2-D)",
        "resolution": f"{resolution} across L",
        "metric": "max deviation outside the band of both experiments",
        "value": float(np.max(devs)),
        "min_deviation": float(np.min(devs)),
        "tolerance": 0.15,
        "steps": steps,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    q = args.quick
    rows = []
    from _report import bench_lock

    with bench_lock():  # its CPU use would disturb others' timings
        for fn, arg in (
            (gaussian, 0.02 if q else 0.01),
            (stefan, 1e-3 if q else 5e-4),
            (hydrostatic, 0.01 if q else 0.005),
            (dam, 20 if q else 40),
        ):
            t0 = time.perf_counter()
            r = fn(arg)
            r["wall_s"] = time.perf_counter() - t0
            r["pass"] = bool(r["value"] <= r["tolerance"])
            rows.append(r)
    cols = ["case", "resolution", "metric", "value", "tolerance", "pass", "steps", "wall_s"]

    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |")
    out = RESULTS / "sph_validation.json"
    out.write_text(json.dumps(rows, indent=2))
    print(f"\nwrote {out} and sph_validation_*.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

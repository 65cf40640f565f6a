"""Time to solution on the 3-D dam break: simulated seconds per CPU-second, adaptive dt.

Used by ``benchmarks/sph_throughput.py`` (``--time-to-solution``, and in its
full run). cgstore runs the dam break to ``T = t sqrt(2 g / L) = 2`` with its
adaptive step (acoustic CFL, force, viscous limits, :mod:`sims.sph.timestep`)
and, as the anchor, with the fixed dt of the throughput rows; SPlisHSPlasH
runs the same scene (same sound speed) with its own adaptive step
(``cflMethod`` 1, CFL factor 0.5, capped at the acoustic limit ``0.4 h / c``).
Each row reports simulated s per CPU-s and the surge front ``Z = x / L`` at the
end with its deviation from the Koshizuka & Oka / Martin & Moyce band (0: inside).
"""

from __future__ import annotations

import math
import time

from sph_throughput import DT, L, run_splishsplash_raw, setup_problems
from sph_validation import front_deviation

T_END = 2.0  # in units of sqrt(L / 2g)

TTS_COLS = [
    "method",
    "dt",
    "fluid",
    "boundary",
    "steps",
    "sim_s",
    "cpu_s",
    "wall_s",
    "sim_s_per_cpu_s",
    "ratio_cpu",
    "front_Z",
    "band_deviation",
    "limit",
    "valid",
    "error",
]


def _cgstore(resolution: int, dt: float | None) -> dict:
    import numpy as np
    from cgstore.sims.sph.scenes import build_scene, dam_break
    from cgstore.sims.sph.solver import Solver

    sc = dam_break(column_width_m=L, resolution=resolution, dim=3)
    sc["solver"]["dt"] = dt
    b = build_scene(sc)
    b.settings.threads = 1
    b.settings.parallel_min_particles = 2**62
    sol = Solver(b.state, b.materials, b.settings)
    t_end = T_END / math.sqrt(2 * 9.81 / L)
    limits: dict[str, int] = {}
    w0, c0 = time.perf_counter(), time.process_time()
    while sol.time < t_end:
        sol.step()
        limits[sol.last_limit] = limits.get(sol.last_limit, 0) + 1
    w, c = time.perf_counter() - w0, time.process_time() - c0
    fluid = b.state.phase == 1
    z = float(b.state.x[fluid, 0].max()) / L
    return {
        "method": "cgstore WCSPH (numba)",
        "dt": "adaptive" if dt is None else f"fixed {dt:g}",
        "fluid": int(fluid.sum()),
        "boundary": int((b.state.phase == 3).sum()),
        "steps": sol.step_count,
        "sim_s": sol.time,
        "cpu_s": c,
        "wall_s": w,
        "front_Z": z,
        "band_deviation": front_deviation(np.array([T_END]), np.array([z]))[0],
        "limit": ", ".join(f"{k} {v}" for k, v in sorted(limits.items())),
        "valid": True,
    }


def time_to_solution_rows(resolution: int, peers: bool = True) -> list[dict]:
    """Rows: cgstore adaptive, cgstore fixed dt, SPlisHSPlasH adaptive (one thread each)."""
    import numpy as np

    _cgstore(4, None)  # loads the numba cache outside the timed runs
    rows = [_cgstore(resolution, None), _cgstore(resolution, DT)]
    if peers:
        t_end = T_END / math.sqrt(2 * 9.81 / L)
        # the same compressibility: Tait stiffness rho0 c^2 / 7 for cgstore's sound speed
        # c (its default 50000 gives 18.7 m/s, cgstore's dam break has 10 x the fastest
        # free-fall speed, 23.9 m/s). Its CFL limits the step by the speed only
        # (dt = 0.4 f 2r / v_max), so it is capped at the acoustic limit 0.4 h / c as
        # cgstore's is, or the weakly compressible column explodes from rest (dt = 5 ms)
        c = 10.0 * math.sqrt(2.0 * 9.81 * 2.0 * L)
        cfg = {"L": L, "r": resolution, "dt": DT, "adaptive": True, "cfl_factor": 0.5}
        cfg.update(stiffness=1000 * c * c / 7, dt_max=0.4 * 2 * (L / resolution) / c)
        cfg.update({"warmup": 0, "steps": None, "stop_at": t_end})
        peer = run_splishsplash_raw(cfg, 1)
        problems = setup_problems(rows[0], peer, None, resolution)
        if not problems and not 0 < peer["front_m"] <= 4 * L + L / resolution:
            problems.append(f"front at {peer['front_m']:.3g} m, outside the tank: unstable")
        if not problems:
            peer["front_Z"] = peer["front_m"] / L
            peer["band_deviation"] = front_deviation(
                np.array([T_END]), np.array([peer["front_Z"]])
            )[0]
        peer.update(dt="adaptive (cflMethod 1)", valid=not problems)
        if problems:
            peer["error"] = "; ".join(problems)
        rows.append(peer)
    for r in rows:
        if r.get("cpu_s"):
            r["sim_s_per_cpu_s"] = r["sim_s"] / r["cpu_s"]
    if peers and rows[-1]["valid"]:
        for r in rows[:2]:
            r["ratio_cpu"] = r["sim_s_per_cpu_s"] / rows[-1]["sim_s_per_cpu_s"]
    return rows

"""SPH throughput: WCSPH dam break in cgstore vs SPlisHSPlasH and PySPH; melting; sleeping.

Usage::

    python benchmarks/sph_throughput.py --quick          # ~3k fluid particles, 30 steps
    python benchmarks/sph_throughput.py                  # ~60k fluid particles, 100 steps

The dam break is the Koshizuka & Oka column (L = 0.146 m, 1 x 2 x 1 L of water,
tank 4 x 3 x 1 L), water only, fixed dt = 1e-4 s. cgstore runs it in-process;
SPlisHSPlasH (``pysplishsplash``, WCSPH = method 0, Akinci boundaries) runs in
a subprocess with the system ``libGLdispatch.so.0`` preloaded (its import
segfaults otherwise on Debian); PySPH (``pysph run dam_break_3d``) where it
installs. Reported: fluid particle-steps per second and per CPU-second
(``time.process_time`` of the solver process, all threads). Then the full
ice-melting model (ice cube in warm air, heat + air model) at several particle
counts (steps/s, CPU time, peak RSS) and the sleeping speed-up on the ice cube in warm
air (full model, one thread, on vs off, with the melt result compared).
Writes ``benchmarks/results/sph_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _memory import peak_rss_mb  # noqa: E402

L = 0.146
DT = 1e-4

_SPLASH = r"""
import json, os, sys, time, tempfile
import pysplishsplash as sph
L, r, nsteps, dt = %(L)r, %(r)d, %(steps)d, %(dt)r
dx = L / r
d = tempfile.mkdtemp()
box = os.path.join(os.path.dirname(sys.executable), "data/models/UnitBox.obj")
scene = {"Configuration": {"particleRadius": dx / 2, "simulationMethod": 0,
         "gravitation": [0, -9.81, 0], "timeStepSize": dt, "cflMethod": 0,
         "boundaryHandlingMethod": 0, "enableVTKExport": False, "enablePartioExport": False,
         "WCSPH": {"stiffness": 50000, "exponent": 7}},
         "Materials": [{"id": "Fluid", "density0": 1000, "viscosityMethod": 1, "viscosity": 0.01}],
         "RigidBodies": [{"geometryFile": box, "translation": [2 * L, 1.5 * L, 0.5 * L],
                          "scale": [4 * L, 3 * L, L], "isDynamic": False, "isWall": True,
                          "mapInvert": True, "mapThickness": 0.0, "mapResolution": [40, 30, 15]}],
         "FluidBlocks": [{"denseMode": 0, "start": [0, 0, 0], "end": [L, 2 * L, L]}]}
p = os.path.join(d, "db.json")
json.dump(scene, open(p, "w"))
base = sph.Exec.SimulatorBase()
base.init(["x", "--no-gui", "--no-cache", "--stopAt", str((nsteps + 5.5) * dt),
           "--output-dir", d, p], "bench")
base.initSimulation()
n = sph.Simulation.getCurrent().getFluidModel(0).numActiveParticles()
marks = []
base.setTimeStepCB(lambda: marks.append((time.perf_counter(), time.process_time())))
base.runSimulation()
(w0, c0), (w1, c1) = marks[4], marks[-1]
print("RESULT " + json.dumps({"fluid": n, "steps": len(marks) - 5, "wall_s": w1 - w0,
                              "cpu_s": c1 - c0}))
base.cleanup()
"""


def run_cgstore_dam_break(resolution: int, steps: int, threads: int = 1) -> dict:
    from cgstore.sims.sph.scenes import build_scene, dam_break
    from cgstore.sims.sph.solver import Solver

    sc = dam_break(column_width_m=L, resolution=resolution, dim=3)
    sc["solver"]["dt"] = DT
    b = build_scene(sc)
    b.settings.threads = threads
    if threads == 1:
        b.settings.parallel_min_particles = 2**62
    sol = Solver(b.state, b.materials, b.settings)
    for _ in range(5):  # warm-up (numba compilation is cached; this excludes it anyway)
        sol.step()
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        sol.step()
    w, c = time.perf_counter() - w0, time.process_time() - c0
    fluid = int((b.state.phase == 1).sum())
    return {
        "method": "cgstore WCSPH (numba)",
        "fluid": fluid,
        "boundary": int((b.state.phase == 3).sum()),
        "steps": steps,
        "wall_s": w,
        "cpu_s": c,
        "threads": sol._threads(),
    }


def run_splishsplash(resolution: int, steps: int) -> dict:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env["LD_PRELOAD"] = "/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0"
    code = _SPLASH % {"L": L, "r": resolution, "steps": steps, "dt": DT}
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=3600
        )
    except subprocess.TimeoutExpired:
        return {"method": "SPlisHSPlasH WCSPH", "error": "timed out"}
    bnd = [ln for ln in out.stdout.splitlines() if "Number of boundary particles" in ln]
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            r = json.loads(line[7:])
            if bnd:
                r["boundary"] = int(bnd[0].split(":")[-1])
            return {"method": "SPlisHSPlasH WCSPH", **r}
    tail = (out.stderr or out.stdout)[-300:]
    return {"method": "SPlisHSPlasH WCSPH", "error": f"rc {out.returncode}: {tail}"}


def run_pysph(steps: int, target_fluid: int) -> dict:
    """PySPH's own ``dam_break_3d`` example (WCSPH, with its obstacle), serial, fixed dt.

    Its spacing is chosen for about ``target_fluid`` fluid particles; the time is
    PySPH's own "Run took" (after its code generation and compilation), single
    threaded, so CPU time = wall time.
    """
    import re
    import shutil

    try:
        import pysph  # noqa: F401
    except ImportError as exc:
        return {"method": "PySPH dam_break_3d", "error": f"not installed ({exc})"}
    exe = shutil.which("pysph") or str(Path(sys.executable).with_name("pysph"))
    dx = 0.04 * (9360 / target_fluid) ** (1 / 3)  # 9360 fluid particles at dx = 0.04
    with tempfile.TemporaryDirectory() as d:
        cmd = [
            exe,
            "run",
            "dam_break_3d",
            "--max-steps",
            str(steps),
            "--disable-output",
            "-d",
            d,
            "--timestep",
            str(DT),
            "--dx",
            f"{dx:.5f}",
            "--n-damp",
            "0",
        ]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    text = out.stdout + out.stderr
    took = re.search(r"Run took: ([0-9.eE+-]+) secs", text)
    fluid = re.search(r"fluid: (\d+)", text)
    if out.returncode or not took or not fluid:
        return {"method": "PySPH dam_break_3d", "error": text[-300:]}
    w = float(took.group(1))
    bnd = re.search(r"boundary: (\d+)", text)
    return {
        "method": "PySPH dam_break_3d (serial)",
        "fluid": int(fluid.group(1)),
        "boundary": int(bnd.group(1)) if bnd else "",
        "steps": steps,
        "wall_s": w,
        "cpu_s": w,
    }


def _melting_child(target: int, steps: int) -> dict:
    from cgstore.sims.sph.scenes import build_scene, ice_cube_warm_air
    from cgstore.sims.sph.solver import Solver

    # the tank is 0.24 m wide: choose the spacing that gives ~target particles
    spacing = 0.24 / round(target ** (1 / 3))
    b = build_scene(ice_cube_warm_air(spacing=spacing))
    sol = Solver(b.state, b.materials, b.settings)
    sol.step()
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        sol.step()
    w, c = time.perf_counter() - w0, time.process_time() - c0
    rss = peak_rss_mb()
    return {
        "particles": b.state.n,
        "steps": steps,
        "threads": sol._threads(),
        "wall_s": w,
        "cpu_s": c,
        "steps_per_s": steps / w,
        "particle_steps_per_cpu_s": b.state.n * steps / c,
        "peak_rss_mb": rss,
    }


def run_melting(target: int, steps: int) -> dict:
    code = (
        f"import sys, json; sys.path.insert(0, {str(ROOT)!r}); "
        "from benchmarks.sph_throughput import _melting_child; "
        f"print('RESULT ' + json.dumps(_melting_child({target}, {steps})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=3600, cwd=ROOT
    )
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return {"target": target, **json.loads(line[7:])}
    return {"target": target, "error": out.stderr[-300:]}


def run_sleeping(steps: int, spacing: float = 0.01, settle: int = 300) -> dict:
    """Sleeping on vs off on the ice cube in warm air (3-D, full model, conductivities x 10).

    Both runs settle first (the damped pre-run, timed apart), then run ``steps``
    steps on one thread (CPU time is the work; on a loaded 2-core machine two
    threads time mostly the scheduler); reported: CPU seconds per step, the
    fraction of air asleep, and how far the heat taken up by the ice and its
    melt fraction differ.
    """
    import numpy as np
    from cgstore.sims.sph.scenes import build_scene, ice_cube_warm_air
    from cgstore.sims.sph.solver import Solver
    from cgstore.sims.sph.state import AIR, ICE

    res = {}
    for sleeping in (False, True):
        sc = ice_cube_warm_air(spacing=spacing)
        sc["bodies"][0]["temperature"] = 0.0
        sc["materials"].update(
            {
                "ice": {"conductivity": 22.2},
                "water": {"conductivity": 6.0},
                "air": {"conductivity": 0.26},
            }
        )
        sc["solver"].update({"sleeping": sleeping, "settle_steps": settle})
        b = build_scene(sc)
        b.settings.threads = 1
        b.settings.parallel_min_particles = 2**62
        ice0, air = b.state.phase == ICE, b.state.phase == AIR
        c0 = time.process_time()
        sol = Solver(b.state, b.materials, b.settings)
        settle_s = time.process_time() - c0
        c0 = time.process_time()
        asleep = []
        for _ in range(steps):
            sol.step()
            asleep.append(float(sol.asleep[air].mean()))
        wall = time.process_time() - c0
        st = sol.state
        heat = float(np.sum(st.mass[ice0] * st.e[ice0]))
        melt = float(np.clip(st.e[ice0] / sol.mat.latent_heat, 0, 1).mean())
        res[sleeping] = (wall, settle_s, heat, melt, float(np.mean(asleep)))
    (w_off, _, h_off, m_off, _), (w_on, s_on, h_on, m_on, frac) = res[False], res[True]
    return {
        "particles": int(b.state.n),
        "steps": steps,
        "settle_steps": settle,
        "settle_cpu_s": s_on,
        "awake_cpu_s_per_step": w_off / steps,
        "sleeping_cpu_s_per_step": w_on / steps,
        "speedup": w_off / w_on,
        "air_asleep_fraction": frac,
        "ice_heat_rel_diff": abs(h_on - h_off) / abs(h_off),
        "melt_fraction_off": m_off,
        "melt_fraction_rel_diff": abs(m_on - m_off) / m_off if m_off else float("nan"),
    }


def _table(rows, cols):
    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (seconds)")
    ap.add_argument("--resolution", type=int, help="particles across the column width")
    ap.add_argument("--steps", type=int)
    ap.add_argument("--skip-peers", action="store_true")
    ap.add_argument("--dam-break-only", action="store_true", help="skip melting and sleeping")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="cgstore numba threads (SPlisHSPlasH gets OMP_NUM_THREADS, default 1)",
    )
    args = ap.parse_args(argv)
    load_before = os.getloadavg()
    res = args.resolution or (12 if args.quick else 31)
    steps = args.steps or (30 if args.quick else 100)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    rows = [run_cgstore_dam_break(res, steps, args.threads)]
    if not args.skip_peers:
        rows.append(run_splishsplash(res, steps))
        rows.append(run_pysph(steps, rows[0]["fluid"]))
    for r in rows:
        if "fluid" in r and "wall_s" in r:
            r["fluid_steps_per_s"] = r["fluid"] * r["steps"] / r["wall_s"]
            if r.get("cpu_s"):
                r["fluid_steps_per_cpu_s"] = r["fluid"] * r["steps"] / r["cpu_s"]
    print(f"## WCSPH dam break, {steps} steps, fixed dt {DT} s\n")
    print(
        _table(
            rows,
            [
                "method",
                "fluid",
                "boundary",
                "steps",
                "wall_s",
                "cpu_s",
                "fluid_steps_per_s",
                "fluid_steps_per_cpu_s",
                "error",
            ],
        )
    )
    if args.dam_break_only:
        return 0
    sizes = [(5_000, 5)] if args.quick else [(50_000, 20), (260_000, 10), (1_000_000, 3)]
    melt = [run_melting(t, n) for t, n in sizes]
    print("\n## Full ice-melting model (ice cube in warm air)\n")
    cols = ["target", "particles", "steps", "threads", "wall_s", "cpu_s", "steps_per_s"]
    cols += ["particle_steps_per_cpu_s", "peak_rss_mb", "error"]
    print(_table(melt, cols))
    sleep = run_sleeping(30 if args.quick else 300, settle=200 if args.quick else 300)
    print("\n## Sleeping (ice cube in warm air, full model, on vs off)\n")
    print(_table([sleep], list(sleep)))
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "sph_throughput.json"
    out.write_text(
        json.dumps(
            {
                "machine": {
                    "python": platform.python_version(),
                    "cpus": os.cpu_count(),
                    "loadavg_before": load_before,
                    "loadavg_after": os.getloadavg(),
                },
                "dam_break": rows,
                "melting": melt,
                "sleeping": sleep,
            },
            indent=2,
            default=str,
        )
    )
    print(f"\nload average before {load_before}, after {os.getloadavg()}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

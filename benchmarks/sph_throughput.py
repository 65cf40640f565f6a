"""SPH throughput: WCSPH dam break in cgstore vs SPlisHSPlasH and PySPH; melting; sleeping.

Usage::

    python benchmarks/sph_throughput.py --quick --dam-break-only   # ~3k fluid particles
    python benchmarks/sph_throughput.py --dam-break-only           # ~60k and ~250k, 1 and 2 threads
    python benchmarks/sph_throughput.py --time-to-solution         # adaptive dt, sim s per CPU-s
    python benchmarks/sph_throughput.py                            # all, with melting and sleeping

The dam break is the Koshizuka & Oka column (L = 0.146 m, 1 x 2 x 1 L of water,
tank 4 x 3 x 1 L), water only, fixed dt = 1e-4 s, ``--resolution`` particles
across L (31: 59,582 fluid; 50: 250,000). cgstore runs it in-process;
SPlisHSPlasH (``pysplishsplash``, WCSPH = method 0, Akinci boundaries) runs in
a subprocess with the system ``libGLdispatch.so.0`` preloaded (its import
segfaults otherwise on Debian), its fluid on cgstore's lattice and its tank
model taken from the installed package; a peer row is marked invalid (no
ratio) unless it ran the stated setup: fluid count within 2 %, the tank's
boundary sampled, the stated number of timed steps (:func:`setup_problems`).
PySPH (``pysph run dam_break_3d``) where it installs. Reported: fluid
particle-steps per second and per CPU-second (``time.process_time`` of the
solver process, all threads), both sides' fluid and boundary counts and the
ratio; both sides run with the same ``OMP_NUM_THREADS`` and
``OMP_WAIT_POLICY``. Then the full ice-melting model (ice cube in warm air,
heat + air model) at several particle counts (steps/s, CPU time, peak RSS) and
the sleeping speed-up on the ice cube in warm air (full model, one thread, on
vs off, with the melt result compared), and the time-to-solution rows
(:mod:`sph_time_to_solution`). Holds the benchmark lock; writes
``benchmarks/results/sph_throughput[_quick][_dam_break|_tts].json``.
"""

from __future__ import annotations

import argparse
import json
import os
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
cfg = json.loads(sys.argv[1])
L, r, dx, dt = cfg["L"], cfg["r"], cfg["L"] / cfg["r"], cfg["dt"]
d = tempfile.mkdtemp()
conf = {"particleRadius": dx / 2, "simulationMethod": 0, "gravitation": [0, -9.81, 0],
        "timeStepSize": dt, "cflMethod": 0, "boundaryHandlingMethod": 0,
        "enableVTKExport": False, "enablePartioExport": False,
        "WCSPH": {"stiffness": cfg.get("stiffness", 50000), "exponent": 7}}
if cfg["adaptive"]:
    conf.update({"cflMethod": 1, "cflFactor": cfg["cfl_factor"],
                 "cflMaxTimeStepSize": cfg["dt_max"]})
h = dx / 2
scene = {"Configuration": conf,
         "Materials": [{"id": "Fluid", "density0": 1000, "viscosityMethod": 1, "viscosity": 0.01}],
         "RigidBodies": [{"geometryFile": cfg["box"], "translation": [2 * L, 1.5 * L, 0.5 * L],
                          "scale": [4 * L + dx, 3 * L + dx, L + dx], "isDynamic": False,
                          "isWall": True, "mapInvert": True, "mapThickness": 0.0,
                          "mapResolution": [40, 30, 15]}],
         # SPlisHSPlasH fills [start + 2r, end - 2r]: this block puts its particles on
         # cgstore's lattice (i + 1/2) dx, 0 <= i < r, 2r and r across; the tank's
         # surface (where SPlisHSPlasH samples its boundary) lies dx / 2 outside it, where
         # cgstore's first wall layer is, so fluid starts one dx from the boundary on both
         "FluidBlocks": [{"denseMode": 0, "start": [-h, -h, -h],
                          "end": [L + h, 2 * L + h, L + h]}]}
p = os.path.join(d, "db.json")
json.dump(scene, open(p, "w"))
base = sph.Exec.SimulatorBase()
base.init(["x", "--no-gui", "--no-cache", "--stopAt", str(cfg["stop_at"]),
           "--output-dir", d, p], "bench")
base.initSimulation()
sim = sph.Simulation.getCurrent()
fm = sim.getFluidModel(0)
n = fm.numActiveParticles()
tm = sph.TimeManager.getCurrent()
marks = []
base.setTimeStepCB(lambda: marks.append((time.perf_counter(), time.process_time(),
                                         tm.getTime())))
base.runSimulation()
w = cfg["warmup"]
last = len(marks) - 1 if cfg["steps"] is None else w + cfg["steps"]
ok = last < len(marks) and last > w
(w0, c0, t0), (w1, c1, t1) = (marks[w], marks[last]) if ok else ((0, 0, 0), (0, 0, 0))
front = float(max(fm.getPosition(i)[0] for i in range(n)))
print("RESULT " + json.dumps({"fluid": n, "steps": last - w if ok else len(marks) - w,
                              "wall_s": w1 - w0, "cpu_s": c1 - c0, "sim_s": t1 - t0,
                              "t_end": marks[-1][2] if marks else 0.0, "front_m": front}))
base.cleanup()
"""


#: SPlisHSPlasH samples the tank's surface (38 L^2) with about 1.9 particles per dx^2;
#: a run outside this band (per dx^2) did not load the stated tank.
BOUNDARY_PER_AREA = (1.0, 3.0)
TANK_AREA_L2 = 2 * (4 * 3 + 4 * 1 + 3 * 1)


def splash_box_model() -> Path:
    """SPlisHSPlasH's own ``UnitBox.obj``, located from the installed package's file list."""
    import importlib.metadata as md

    try:
        files = md.files("pysplishsplash") or []
    except md.PackageNotFoundError as exc:
        raise FileNotFoundError("pysplishsplash is not installed") from exc
    for f in files:
        if str(f).endswith("data/models/UnitBox.obj"):
            path = Path(f.locate()).resolve()
            if path.is_file():
                return path
    raise FileNotFoundError("pysplishsplash's data/models/UnitBox.obj is missing")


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
        "resolution": resolution,
        "fluid": fluid,
        "boundary": int((b.state.phase == 3).sum()),
        "steps": steps,
        "wall_s": w,
        "cpu_s": c,
        "threads": sol._threads(),
    }


def run_splishsplash_raw(cfg: dict, threads: int = 1) -> dict:
    """Run the SPlisHSPlasH child with ``cfg``; its RESULT plus the boundary count it logs."""
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(threads)
    # the wait policy cgstore runs with (sims/sph/__init__.py), unless the user chose one
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    env["LD_PRELOAD"] = "/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0"
    name = "SPlisHSPlasH WCSPH"
    try:
        cfg = {**cfg, "box": str(splash_box_model())}
    except FileNotFoundError as exc:
        return {"method": name, "error": str(exc)}
    try:
        out = subprocess.run(
            [sys.executable, "-c", _SPLASH, json.dumps(cfg)],
            env=env,
            capture_output=True,
            text=True,
            timeout=3600,
        )
    except subprocess.TimeoutExpired:
        return {"method": name, "error": "timed out"}
    bnd = [ln for ln in out.stdout.splitlines() if "Number of boundary particles" in ln]
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            r = json.loads(line[7:])
            r["boundary"] = int(bnd[0].split(":")[-1]) if bnd else 0
            return {"method": name, "threads": threads, **r}
    lines = (out.stderr or out.stdout).strip().splitlines() or [""]
    return {"method": name, "error": f"rc {out.returncode}: {lines[-1][-200:]}"}


def run_splishsplash(resolution: int, steps: int, threads: int = 1) -> dict:
    cfg = {"L": L, "r": resolution, "dt": DT, "adaptive": False, "warmup": 5, "steps": steps}
    cfg["stop_at"] = (cfg["warmup"] + steps + 2.5) * DT
    return run_splishsplash_raw(cfg, threads)


def setup_problems(ours: dict, peer: dict, steps: int | None, resolution: int) -> list[str]:
    """Why ``peer`` did not run the stated setup (empty: it did).

    Stated: fluid count within 2 % of cgstore's, the tank's boundary sampled
    (:data:`BOUNDARY_PER_AREA` particles per dx^2 of its surface), and exactly
    ``steps`` timed steps (``None``: any).
    """
    if "error" in peer:
        return [peer["error"]]
    out = []
    if abs(peer["fluid"] / ours["fluid"] - 1) > 0.02:
        out.append(f"fluid {peer['fluid']} vs cgstore {ours['fluid']} (more than 2 % apart)")
    per_area = peer["boundary"] / (TANK_AREA_L2 * resolution**2)
    lo, hi = BOUNDARY_PER_AREA
    if not lo <= per_area <= hi:
        out.append(
            f"boundary {peer['boundary']} = {per_area:.2f} per dx^2 of the tank "
            f"(expected {lo}..{hi}: the tank was not loaded)"
        )
    if steps is not None and peer["steps"] != steps:
        out.append(f"{peer['steps']} timed steps, expected {steps}")
    return out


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


def dam_break_rows(resolutions, thread_counts, steps_of, peers: bool) -> list[dict]:
    """cgstore and SPlisHSPlasH (then PySPH) on the same dam break, per size and thread count.

    A peer row whose setup differs from the stated one (:func:`setup_problems`)
    is kept with ``valid = False`` and its reasons, and gets no ratio.
    """
    rows = []
    for res in resolutions:
        steps = steps_of(res)
        for threads in thread_counts:
            ours = run_cgstore_dam_break(res, steps, threads)
            ours["valid"] = True
            rows.append(ours)
            if not peers:
                continue
            peer = run_splishsplash(res, steps, threads)
            problems = setup_problems(ours, peer, steps, res)
            peer["resolution"] = res
            peer["valid"] = not problems
            if problems:
                peer["error"] = "; ".join(problems)
            rows.append(peer)
            for r in (ours, peer):
                if r.get("cpu_s"):
                    r["fluid_steps_per_s"] = r["fluid"] * r["steps"] / r["wall_s"]
                    r["fluid_steps_per_cpu_s"] = r["fluid"] * r["steps"] / r["cpu_s"]
            if peer["valid"]:
                ours["ratio_cpu"] = ours["fluid_steps_per_cpu_s"] / peer["fluid_steps_per_cpu_s"]
                ours["ratio_wall"] = ours["fluid_steps_per_s"] / peer["fluid_steps_per_s"]
        if peers and res == resolutions[0]:
            rows.append(run_pysph(steps, rows[0]["fluid"]))
    for r in rows:
        if "fluid" in r and r.get("cpu_s") and "fluid_steps_per_cpu_s" not in r:
            r["fluid_steps_per_s"] = r["fluid"] * r["steps"] / r["wall_s"]
            r["fluid_steps_per_cpu_s"] = r["fluid"] * r["steps"] / r["cpu_s"]
    return rows


DAM_COLS = [
    "method",
    "threads",
    "fluid",
    "boundary",
    "steps",
    "wall_s",
    "cpu_s",
    "fluid_steps_per_s",
    "fluid_steps_per_cpu_s",
    "ratio_cpu",
    "ratio_wall",
    "valid",
    "error",
]


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def main(argv=None) -> int:
    from _report import bench_lock, markdown_table, measured, save

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (seconds)")
    ap.add_argument(
        "--resolution",
        type=_ints,
        help="particles across the column width, comma separated (default 31,50: "
        "~60k and ~250k fluid particles)",
    )
    ap.add_argument("--steps", type=int, help="timed steps (default 100, 40 above 200k)")
    ap.add_argument("--skip-peers", action="store_true")
    ap.add_argument("--dam-break-only", action="store_true", help="skip melting and sleeping")
    ap.add_argument(
        "--time-to-solution",
        action="store_true",
        help="only the adaptive-dt row: simulated s per CPU-s on the 3-D dam break",
    )
    ap.add_argument(
        "--threads",
        type=_ints,
        default=[1, 2],
        help="thread counts, comma separated (cgstore numba threads, SPlisHSPlasH "
        "OMP_NUM_THREADS; default 1,2)",
    )
    args = ap.parse_args(argv)
    resolutions = args.resolution or ([12] if args.quick else [31, 50])

    def steps_of(res: int) -> int:
        if args.steps:
            return args.steps
        return 30 if args.quick else (100 if res < 40 else 40)

    payload: dict = {}
    with bench_lock(), measured() as m:
        if not args.time_to_solution:
            rows = dam_break_rows(resolutions, args.threads, steps_of, not args.skip_peers)
            payload["dam_break"] = rows
            print(f"## WCSPH dam break (3-D), fixed dt {DT} s\n")
            print(markdown_table(rows, DAM_COLS))
        if args.time_to_solution or not args.dam_break_only:
            from sph_time_to_solution import TTS_COLS, time_to_solution_rows

            tts_res = args.resolution[0] if args.resolution else (12 if args.quick else 20)
            tts = time_to_solution_rows(tts_res, not args.skip_peers)
            payload["time_to_solution"] = tts
            print("\n## Time to solution: adaptive dt, 3-D dam break\n")
            print(markdown_table(tts, TTS_COLS))
        if not (args.dam_break_only or args.time_to_solution):
            sizes = [(5_000, 5)] if args.quick else [(50_000, 20), (260_000, 10), (1_000_000, 3)]
            melt = [run_melting(t, n) for t, n in sizes]
            print("\n## Full ice-melting model (ice cube in warm air)\n")
            cols = ["target", "particles", "steps", "threads", "wall_s", "cpu_s", "steps_per_s"]
            cols += ["particle_steps_per_cpu_s", "peak_rss_mb", "error"]
            print(markdown_table(melt, cols))
            sleep = run_sleeping(30 if args.quick else 300, settle=200 if args.quick else 300)
            print("\n## Sleeping (ice cube in warm air, full model, on vs off)\n")
            print(markdown_table([sleep], list(sleep)))
            payload.update(melting=melt, sleeping=sleep)
    payload["measured"] = m.as_dict()
    name = "sph_throughput" + ("_quick" if args.quick else "")
    if args.time_to_solution:
        name += "_tts"
    elif args.dam_break_only:
        name += "_dam_break"
    out = save(name, payload)
    print(f"\nload average {m.load_start} -> {m.load_end}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

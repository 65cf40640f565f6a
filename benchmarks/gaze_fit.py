"""Per-cycle fit of the visuomotor model: time and RMSE against two simple baselines.

Methods, all run in the same process on the same curves:

``cgstore``
    :func:`sims.gaze.fit.fit_trial`: per cycle, bounded least squares of
    head *and* eye pitch together (shared peak amplitude through alpha,
    widths, lag, baselines).
``gaussian (curve_fit)``
    the anchor: per cycle, an independent Gaussian + offset fitted to the
    head and to the eye separately with :func:`scipy.optimize.curve_fit`
    (the same curve family without the head/eye coupling of Eq. 6).
``sinusoid``
    one sinusoid at the median step frequency (+ offset) fitted to each
    whole signal with ``curve_fit`` (the "cyclic function" the paper rejects).

Data: generated walking trials (an obstacle every 6 m, noise 0.3 deg,
``--cycles`` cycles) with their true curves and per-cycle head amplitude; a
harder one with 1.5 deg eye noise and 30 % of the time lost to blinks
(``*_err_vs_truth`` compares each fit with the noise-free curves, over the
cycles where the method fitted the eye: ``eye_cycles``; cgstore leaves out
the eye of a cycle whose peak falls in a blink); and the head pitch of every
real C3D and BVH trial in ``../shared/data`` that holds a head (markers of a
known set or a BVH ``Head`` joint; cycles from the file's events, else
detected heel strikes), per cycle (``rmse_head_per_cycle_deg`` in the JSON);
trials without a head are listed with the reason. The mean per-cycle error also counts cycles
whose fit failed, so a baseline that breaks down shows. Prints a markdown table, writes
``results/gaze_fit.json``, ``results/gaze_fit_<quick|full>.md`` and
``results/gaze_fit.png`` (time vs RMSE).

    python benchmarks/gaze_fit.py            # 50, 200, 800 cycles
    python benchmarks/gaze_fit.py --quick    # 20 cycles
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _report import RESULTS, markdown_table, save  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def _gauss(t, a, m, s, c):
    return a * np.exp(-((t - m) ** 2) / (2 * s * s)) + c


def gaussian_baseline(t, y, starts, ends):
    """Per-cycle Gaussian + offset with curve_fit; returns fitted curve and amplitudes."""
    out = np.full_like(y, np.nan)
    amps = []
    for t0, t1 in zip(starts, ends, strict=True):
        sel = (t >= t0) & (t <= t1) & np.isfinite(y)
        ts, ys = t[sel], y[sel]
        T = t1 - t0
        p0 = [ys.max() - np.percentile(ys, 10), t0 + T / 2, T / 4, np.percentile(ys, 10)]
        try:
            p, _ = curve_fit(_gauss, ts, ys, p0=p0, maxfev=4000)
        except RuntimeError:
            p = p0
        out[sel] = _gauss(ts, *p)
        amps.append(p[0])
    return out, np.asarray(amps)


def sinusoid_baseline(t, y, period):
    ok = np.isfinite(y)

    def f(x, a, phi, c):
        return a * np.sin(2 * np.pi * x / period + phi) + c

    best = None
    for phi0 in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        try:
            p, _ = curve_fit(f, t[ok], y[ok], p0=[np.std(y[ok]), phi0, np.mean(y[ok])])
        except RuntimeError:
            continue
        r = np.sum((f(t[ok], *p) - y[ok]) ** 2)
        if best is None or r < best[0]:
            best = (r, p)
    return f(t, *best[1])


def cycle_rmse_list(t, y, model, starts, ends):
    """Per-cycle RMSE (deg) of ``model`` against ``y`` (NaN for a cycle without samples)."""
    vals = []
    for t0, t1 in zip(starts, ends, strict=True):
        sel = (t >= t0) & (t <= t1) & np.isfinite(y) & np.isfinite(model)
        rmse = np.sqrt(np.mean((y[sel] - model[sel]) ** 2)) if sel.sum() else np.nan
        vals.append(math.degrees(float(rmse)))
    return vals


def cycle_rmse_deg(t, y, model, starts, ends):
    return float(np.nanmean(cycle_rmse_list(t, y, model, starts, ends)))


def run_case(label, t, head, eye, cycles, truth_amp=None, truth=None):
    from cgstore.sims.gaze import fit

    rows = []
    starts, ends = cycles.start, cycles.end
    t_start = time.perf_counter()
    res = fit.fit_trial(t, head, cycles, t_eye=t if eye is not None else None, eye=eye)
    dt = time.perf_counter() - t_start
    mh = fit.model_curve(res, t, "head")
    row = {
        "case": label,
        "method": "cgstore",
        "cycles": int(starts.size),
        "time_s": dt,
        "rmse_head_deg": cycle_rmse_deg(t, head, mh, starts, ends),
        "rmse_head_per_cycle_deg": cycle_rmse_list(t, head, mh, starts, ends),
    }
    if eye is not None:
        me = fit.model_curve(res, t, "eye")
        row["rmse_eye_deg"] = cycle_rmse_deg(t, eye, me, starts, ends)
        row["eye_cycles"] = int(np.sum(np.isfinite(res.rmse_eye_deg)))
        if truth is not None:
            row["eye_err_vs_truth_deg"] = cycle_rmse_deg(t, truth[1], me, starts, ends)
    if truth is not None:
        row["head_err_vs_truth_deg"] = cycle_rmse_deg(t, truth[0], mh, starts, ends)
    if truth_amp is not None:
        amp = res.table()[:, 0]
        row["amp_err_deg"] = math.degrees(float(np.mean(np.abs(amp - truth_amp))))
    rows.append(row)

    t_start = time.perf_counter()
    gh, amps = gaussian_baseline(t, head, starts, ends)
    ge = gaussian_baseline(t, eye, starts, ends)[0] if eye is not None else None
    dt = time.perf_counter() - t_start
    row = {
        "case": label,
        "method": "gaussian (curve_fit)",
        "cycles": int(starts.size),
        "time_s": dt,
        "rmse_head_deg": cycle_rmse_deg(t, head, gh, starts, ends),
        "rmse_head_per_cycle_deg": cycle_rmse_list(t, head, gh, starts, ends),
    }
    if ge is not None:
        row["rmse_eye_deg"] = cycle_rmse_deg(t, eye, ge, starts, ends)
        row["eye_cycles"] = int(starts.size)
        if truth is not None:
            row["eye_err_vs_truth_deg"] = cycle_rmse_deg(t, truth[1], ge, starts, ends)
    if truth is not None:
        row["head_err_vs_truth_deg"] = cycle_rmse_deg(t, truth[0], gh, starts, ends)
    if truth_amp is not None:
        row["amp_err_deg"] = math.degrees(float(np.mean(np.abs(amps - truth_amp))))
    rows.append(row)

    t_start = time.perf_counter()
    period = float(np.median(ends - starts))
    sh = sinusoid_baseline(t, head, period)
    se = sinusoid_baseline(t, eye, period) if eye is not None else None
    dt = time.perf_counter() - t_start
    row = {
        "case": label,
        "method": "sinusoid",
        "cycles": int(starts.size),
        "time_s": dt,
        "rmse_head_deg": cycle_rmse_deg(t, head, sh, starts, ends),
        "rmse_head_per_cycle_deg": cycle_rmse_list(t, head, sh, starts, ends),
    }
    if se is not None:
        row["rmse_eye_deg"] = cycle_rmse_deg(t, eye, se, starts, ends)
        row["eye_cycles"] = int(starts.size)
        if truth is not None:
            row["eye_err_vs_truth_deg"] = cycle_rmse_deg(t, truth[1], se, starts, ends)
    if truth is not None:
        row["head_err_vs_truth_deg"] = cycle_rmse_deg(t, truth[0], sh, starts, ends)
    rows.append(row)
    return rows


def synthetic(
    n_cycles: int, seed: int = 0, eye_noise_deg: float = 0.3, blink_fraction: float = 0.0
):
    from cgstore.sims.gaze import model

    ch = model.Character(alpha=1.8, sigma_h_s=0.075, sigma_e_s=0.055, t_e_s=0.035)
    sc = model.SCENES["walking"]
    length = n_cycles * sc.step_time_s * sc.speed_m_s
    obstacles = [model.Obstacle((x, 0.0, 0.0)) for x in np.arange(6.0, length + 6.0, 6.0)]
    gen = model.generate_scene(
        "walking", obstacles, ch, fps=120.0, duration_s=n_cycles * sc.step_time_s
    )
    rng = np.random.default_rng(seed)
    noise = math.radians(0.3)
    head = gen.head_pitch + rng.normal(0, noise, gen.time_s.size)
    eye = gen.eye_pitch + rng.normal(0, math.radians(eye_noise_deg), gen.time_s.size)
    if blink_fraction > 0:  # blinks: runs of ~0.15 s of missing eye samples
        n_blinks = int(blink_fraction * gen.time_s[-1] / 0.15)
        for s in rng.integers(0, gen.time_s.size - 18, n_blinks):
            eye[s : s + 18] = np.nan
    keep = gen.head_peak != 0
    cyc = model.Cycles(gen.cycles.start[keep], np.minimum(gen.cycles.end[keep], gen.time_s[-1]))
    return gen.time_s, head, eye, cyc, gen.head_peak[keep], (gen.head_pitch, gen.eye_pitch)


def real_trials():
    """Every C3D and BVH in ../shared/data with a head, fitted as ``cgstore gaze fit`` does.

    Returns ``([(label, t, head pitch, cycles), ...], [(file, reason not fitted), ...])``:
    head from the file's head markers or BVH Head joint (any known set), cycles from
    the file's events where present, else detected heel strikes.
    """
    import warnings

    from cgstore.formats import registry
    from cgstore.formats.errors import CgstoreError
    from cgstore.sims.gaze import gait
    from cgstore.sims.gaze.pipeline import head_pitch

    files = sorted((DATA / "mocap").glob("*.c3d")) + sorted((DATA / "bvh").glob("*.bvh"))
    out, skipped = [], []
    for path in files:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                ds = next(iter(registry.read(path).values()))
            clock, head, _, how = head_pitch(ds, "auto")
            cyc, used = gait.trial_cycles(ds)
        except CgstoreError as exc:
            skipped.append((path.name, str(exc).split(";")[0][:160]))
            continue
        label = f"{path.name} ({how.get('method')}, {used})"
        out.append((label, np.asarray(ds[clock].values, float), head, cyc))
    return out, skipped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one small synthetic size")
    ap.add_argument("--cycles", type=int, nargs="*", default=None)
    args = ap.parse_args()
    sizes = args.cycles or ([20] if args.quick else [50, 200, 800])
    rows = []
    for n in sizes:
        t, head, eye, cyc, amp, truth = synthetic(n)
        rows += run_case(f"synthetic {n}", t, head, eye, cyc, truth_amp=amp, truth=truth)
    n = sizes[0]
    t, head, eye, cyc, amp, truth = synthetic(n, seed=1, eye_noise_deg=1.5, blink_fraction=0.3)
    rows += run_case(f"noisy eye + blinks {n}", t, head, eye, cyc, truth_amp=amp, truth=truth)
    real, skipped = real_trials()
    for label, t, head, cyc in real:
        rows += run_case(label, t, head, None, cyc)
    cols = [
        "case",
        "method",
        "cycles",
        "time_s",
        "rmse_head_deg",
        "rmse_eye_deg",
        "eye_cycles",
        "head_err_vs_truth_deg",
        "eye_err_vs_truth_deg",
        "amp_err_deg",
    ]
    table = markdown_table(rows, cols)
    skipped_md = "\n".join(f"- {name}: {why}" for name, why in skipped)
    print(table)
    print("\nreal trials without a head (not fitted):\n" + skipped_md)
    path = save("gaze_fit", {"rows": rows, "sizes": sizes, "skipped": skipped})
    tag = "quick" if args.quick else "full"
    (RESULTS / f"gaze_fit_{tag}.md").write_text(
        table + "\n\nReal trials without a head (not fitted):\n\n" + skipped_md + "\n"
    )
    print(f"\nwrote {path} and {RESULTS / f'gaze_fit_{tag}.md'}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for method, marker in (("cgstore", "o"), ("gaussian (curve_fit)", "s"), ("sinusoid", "^")):
        pts = [(r["time_s"], r["rmse_head_deg"]) for r in rows if r["method"] == method]
        ax.loglog(*zip(*pts, strict=True), marker=marker, ls="", label=method)
    ax.set_xlabel("fit time [s]")
    ax.set_ylabel("mean per-cycle head RMSE [deg]")
    ax.legend()
    fig.tight_layout()
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "gaze_fit.png", dpi=90)
    print(f"wrote {RESULTS / 'gaze_fit.png'}")


if __name__ == "__main__":
    main()

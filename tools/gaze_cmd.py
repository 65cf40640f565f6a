"""``cgstore gaze``: fit the visuomotor model to a trial, generate head/eye curves, plot fits."""

from __future__ import annotations

import click
from cgstore.tools.options import force_option

command = click.Group(
    "gaze",
    help="Visuomotor gaze model (Iwao et al.): fit head/eye pitch per gait cycle, "
    "generate curves for walking, running and stairs (BVH or store), plot fits.",
)


def _group(store_path: str, trial: str) -> str:
    from cgstore.formats.store import resolve_group

    trial = trial.strip("/")
    candidates = [trial] if trial.startswith("gaze/") else [f"gaze/{trial}", trial]
    last = None
    for c in candidates:
        try:
            return resolve_group(store_path, c)
        except Exception as exc:  # StoreError: try the next spelling
            last = exc
    raise last  # type: ignore[misc]


def _obstacle(text: str) -> list[float]:
    """``X`` (along the path), ``X,Y,Z`` or ``X,Y,Z,SALIENCY`` -> [x, y, z, saliency]."""
    from cgstore.formats.errors import CgstoreError

    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) == 1:
        vals = [vals[0], 0.0, 0.0]
    if len(vals) not in (3, 4):
        raise CgstoreError(f"bad obstacle {text!r}; expected X, X,Y,Z or X,Y,Z,SALIENCY (metres)")
    return vals + [1.0] * (4 - len(vals))


@command.command("fit")
@click.argument("store", type=click.Path(exists=True, dir_okay=False))
@click.argument("trial")
@click.option(
    "--cycles",
    "kind",
    type=click.Choice(["step", "stride"]),
    default="step",
    show_default=True,
    help="Fit per step (one head peak) or per stride (two).",
)
@click.option(
    "--events",
    "cycle_source",
    type=click.Choice(["auto", "events", "stored", "detect"]),
    default="auto",
    show_default=True,
    help="Cycles from the file's events, the trial's stored cycles, or detected heel strikes.",
)
@click.option(
    "--head",
    "head_source",
    type=click.Choice(["auto", "stored", "markers", "bvh", "imu"]),
    default="auto",
    show_default=True,
    help="Where the head pitch comes from.",
)
@click.option("--foot", type=click.Choice(["left", "right"]), default="right", show_default=True)
@click.option(
    "--obstacle", default=None, help="Obstacle X,Y,Z (m, mocap frame): adds theta_G, beta."
)
@click.option("--fix-mu", is_flag=True, help="Keep the peak at mid-cycle (the paper's mu = T_F/2).")
@click.option(
    "--head-markers",
    default=None,
    help="Head markers: FRONT/BACK pairs (LFHD/LBHD,RFHD/RBHD) or three or more names for a "
    "rigid-body (Kabsch) fit. Default: a known set (Plug-in Gait, Qualisys), or the BVH Head.",
)
@click.option(
    "--foot-markers",
    default=None,
    help="LEFT_HEEL,RIGHT_HEEL[,LEFT_TOE,RIGHT_TOE] for heel-strike detection "
    "(default: found by name; BVH: LeftFoot/RightFoot).",
)
@click.option(
    "--subject", default=None, help="Label prefix of the walker (Daphnee for Daphnee:LFHD)."
)
@click.option("--json", "as_json", is_flag=True, help="Print the per-cycle table as JSON.")
def fit_command(
    store: str,
    trial: str,
    kind: str,
    cycle_source: str,
    head_source: str,
    foot: str,
    obstacle: str | None,
    fix_mu: bool,
    head_markers: str | None,
    foot_markers: str | None,
    subject: str | None,
    as_json: bool,
) -> None:
    """Fit the model to TRIAL of STORE per cycle and store the fit in the trial's group."""
    import json
    import math

    import numpy as np
    from cgstore.formats import store as st
    from cgstore.sims.gaze.pipeline import fit_dataset

    group = _group(store, trial)
    ds = st.open_dataset(store, group).load()
    fitted, result = fit_dataset(
        ds,
        kind=kind,
        cycle_source=cycle_source,
        head_source=head_source,
        foot=foot,
        obstacle=_obstacle(obstacle)[:3] if obstacle else None,
        fix_mu=fix_mu,
        head_markers=head_markers,
        foot_markers=[m.strip() for m in foot_markers.split(",")] if foot_markers else None,
        subject=subject,
    )
    ds.close()
    st.write_dataset(store, group, fitted, if_exists="replace_group")
    rows = []
    for k, f in enumerate(result.fits):
        p = f.params
        rows.append(
            {
                "cycle": k,
                "start_s": float(result.cycles.start[k]),
                "end_s": float(result.cycles.end[k]),
                "theta_hmax_deg": math.degrees(p["theta_hmax"]),
                "mu_s": p["mu"],
                "sigma_h_s": p["sigma_h"],
                "alpha": p.get("alpha", float("nan")),
                "rmse_head_deg": f.rmse_head_deg,
                "rmse_eye_deg": f.rmse_eye_deg,
            }
        )
    how = json.loads(fitted.attrs.get("fit_head_method", "{}"))
    strikes = json.loads(fitted.attrs.get("fit_strike_check", "{}"))
    eye_note = str(fitted.attrs.get("fit_eye_note", ""))
    if as_json:
        click.echo(
            json.dumps(
                {
                    "group": group,
                    "cycle_source": fitted.attrs["fit_cycle_source"],
                    "head_source": fitted.attrs["fit_head_source"],
                    "head": how,
                    "strike_check": strikes,
                    "eye_note": eye_note,
                    "cycles": rows,
                },
                indent=2,
            )
        )
        return
    click.echo(
        f"{group}: {len(rows)} {kind} cycles (heel strikes: {fitted.attrs['fit_cycle_source']}, "
        f"head pitch: {fitted.attrs['fit_head_source']})"
    )
    if how:
        who = f", subject {how['subject']!r}" if how.get("subject") else ""
        click.echo(
            f"head: {how.get('method')} ({how.get('markers', '')}{who}), "
            f"up axis {how.get('up_axis', '?')}"
        )
    if "n_recorded" in strikes:
        click.echo(
            f"heel strikes: {strikes['n_recorded']} recorded, {strikes['n_detected']} detected, "
            f"{strikes['n_matched']} matched (mean offset {1000 * strikes['mean_offset_s']:+.0f} "
            f"ms, max {1000 * strikes['max_abs_offset_s']:.0f} ms), {strikes['missed']} missed, "
            f"{strikes['extra']} extra"
        )
    elif strikes.get("detection"):
        click.echo(f"heel strikes: detection {strikes['detection']}")
    click.echo(
        "cycle  start_s  end_s  theta_Hmax_deg  sigma_H_s  alpha  rmse_head_deg  rmse_eye_deg"
    )
    for r in rows:
        click.echo(
            f"{r['cycle']:5d}  {r['start_s']:7.3f}  {r['end_s']:5.3f}  "
            f"{r['theta_hmax_deg']:14.2f}  {r['sigma_h_s']:9.3f}  {r['alpha']:5.2f}  "
            f"{r['rmse_head_deg']:13.3f}  {r['rmse_eye_deg']:12.3f}"
        )
    click.echo(f"mean RMSE head: {np.nanmean(result.rmse_head_deg):.3f} deg")
    if eye_note:
        click.echo(f"rmse_eye_deg nan: {eye_note}")


@command.command("generate")
@click.argument("out", type=click.Path(dir_okay=False))
@click.option(
    "--scene",
    type=click.Choice(["walking", "running", "stairs"]),
    default="walking",
    show_default=True,
)
@click.option(
    "--obstacle",
    "obstacles",
    multiple=True,
    help="Obstacle along-path distance (m), or X,Y,Z[,SALIENCY]; repeatable.",
)
@click.option(
    "--choice",
    type=click.Choice(["nearest", "saliency"]),
    default="nearest",
    show_default=True,
    help="Which of several obstacles a cycle attends to.",
)
@click.option(
    "--path",
    "path_text",
    default=None,
    help="Ground-plane waypoints X,Y;X,Y;... (m); default: straight along +X.",
)
@click.option("--fps", default=120.0, show_default=True, help="Output frame rate (Hz).")
@click.option(
    "--duration", default=None, type=float, help="Seconds (default: past the last obstacle)."
)
@click.option("--alpha", default=1.5, show_default=True, help="Head/eye ratio (carefulness).")
@click.option("--sigma-h", default=0.08, show_default=True, help="Head Gaussian width (s).")
@click.option("--sigma-e", default=0.06, show_default=True, help="Eye Gaussian width (s).")
@click.option("--t-e", default=0.03, show_default=True, help="Eye lag (s).")
@click.option("--eye-height", default=1.6, show_default=True, help="Eye height (m).")
@click.option("--theta-b", default=0.0, show_default=True, help="Body pitch (deg).")
@click.option("--theta-vmax", default=None, type=float, help="View angle (deg; scene default).")
@click.option("--beta", default=20.0, show_default=True, help="View-angle distance scale (m/rad).")
@click.option("--group", default="gaze/generated", show_default=True, help="Group (store output).")
@force_option
def generate_command(
    out: str,
    scene: str,
    obstacles: tuple[str, ...],
    choice: str,
    path_text: str | None,
    fps: float,
    duration: float | None,
    alpha: float,
    sigma_h: float,
    sigma_e: float,
    t_e: float,
    eye_height: float,
    theta_b: float,
    theta_vmax: float | None,
    beta: float,
    group: str,
    force: bool,
) -> None:
    """Generate head/eye curves for a scene and write OUT (.bvh: skeleton; .h5: gaze store)."""
    import math
    from pathlib import Path

    from cgstore.formats import registry
    from cgstore.formats.errors import CgstoreError
    from cgstore.sims.gaze.generate import to_dataset
    from cgstore.sims.gaze.model import Attention, Character, Obstacle, generate_scene

    obs = []
    for text in obstacles:
        vals = _obstacle(text)
        obs.append(Obstacle((vals[0], vals[1], vals[2]), vals[3]))
    if scene != "stairs" and not obs:
        raise CgstoreError(f"scene {scene!r} needs at least one --obstacle (e.g. --obstacle 5)")
    waypoints = None
    if path_text:
        try:
            waypoints = [tuple(float(v) for v in p.split(",")) for p in path_text.split(";") if p]
        except ValueError:
            waypoints = []
        if len(waypoints) < 2 or any(len(w) != 2 for w in waypoints):
            raise CgstoreError(f"bad --path {path_text!r}; expected X,Y;X,Y[;...] (two or more)")
    gen = generate_scene(
        scene,
        obs,
        Character(alpha, sigma_h, sigma_e, t_e, eye_height, math.radians(theta_b), beta),
        fps=fps,
        duration_s=duration,
        attention=Attention(choice),
        theta_vmax_rad=math.radians(theta_vmax) if theta_vmax is not None else None,
        path=waypoints,
    )
    ds = to_dataset(gen, trial=Path(out).stem)
    key = "/" + group.strip("/")
    spec = registry.write(out, {key: ds}, overwrite=force)
    click.echo(
        f"wrote {out} ({spec.name}): {scene}, {ds.sizes['time_bvh']} frames at {fps:g} Hz, "
        f"{ds.sizes.get('cycle', 0)} cycles, {len(gen.obstacles)} obstacles"
    )


@command.command("plot")
@click.argument("store", type=click.Path(exists=True, dir_okay=False))
@click.argument("trial")
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--max-cycles", default=12, show_default=True)
def plot_command(store: str, trial: str, out: str, max_cycles: int) -> None:
    """Plot measured vs model head/eye pitch per cycle of a fitted TRIAL as a PNG."""
    from cgstore.formats import store as st
    from cgstore.sims.gaze.plots import plot_fit

    group = _group(store, trial)
    ds = st.open_dataset(store, group).load()
    path = plot_fit(ds, out, max_cycles=max_cycles)
    click.echo(f"wrote {path}")


@command.command("normalise")
@click.argument("store", type=click.Path(exists=True, dir_okay=False))
@click.argument("trial")
@click.option(
    "--variable",
    default="head",
    show_default=True,
    help="Stream variable to normalise, or 'head' (the head pitch, from any head source).",
)
@click.option("--cycles", "kind", type=click.Choice(["step", "stride"]), default="step")
@click.option("--points", default=101, show_default=True, help="Samples over 0-100 %.")
@click.option("--head-markers", default=None, help="As for `gaze fit`.")
@click.option("--json", "as_json", is_flag=True, help="Print percent, mean, std, n as JSON.")
def normalise_command(
    store: str,
    trial: str,
    variable: str,
    kind: str,
    points: int,
    head_markers: str | None,
    as_json: bool,
) -> None:
    """Time-normalise a curve of TRIAL to % of gait cycle: mean and spread over cycles."""
    import json

    import numpy as np
    from cgstore.formats import store as st
    from cgstore.sims.gaze import gait
    from cgstore.sims.gaze.pipeline import head_pitch
    from cgstore.sims.gaze.processing import normalise_cycles

    group = _group(store, trial)
    ds = st.open_dataset(store, group).load()
    if variable == "head":
        clock, values, _, _ = head_pitch(ds, head_markers=head_markers)
        units = "rad"
    else:
        from cgstore.formats.errors import ParameterError

        if variable not in ds or not str(ds[variable].dims[0]).startswith("time_"):
            raise ParameterError(f"{group}: no stream variable {variable!r}")
        clock, values = str(ds[variable].dims[0]), ds[variable].values
        units = str(ds[variable].attrs.get("units", ""))
    cycles, used = gait.trial_cycles(ds, kind=kind)
    res = normalise_cycles(ds[clock].values, values, cycles.start, cycles.end, points)
    ds.close()
    scale = 180.0 / np.pi if units == "rad" else 1.0
    shown = "deg" if units == "rad" else units
    if as_json:
        out = {k: np.asarray(res[k]).tolist() for k in ("percent", "n")}
        out.update({k: (np.asarray(res[k]) * scale).tolist() for k in ("mean", "std")})
        payload = {"group": group, "variable": variable, "units": shown, "cycles": used}
        click.echo(json.dumps({**payload, "n_cycles": int(cycles.start.size), **out}))
        return
    click.echo(f"{group}: {variable} over {cycles.start.size} {kind} cycles ({used}), {shown}")
    click.echo("percent     mean      std   n")
    for i in range(0, points, max(1, (points - 1) // 10)):
        click.echo(
            f"{res['percent'][i]:7.1f} {res['mean'][i] * scale:8.3f} "
            f"{res['std'][i] * scale:8.3f} {res['n'][i]:3d}"
        )

"""``cgstore sim``: run, resume and summarise SPH ice-melting simulations."""

from __future__ import annotations

import click
from cgstore.tools.options import force_option

command = click.Group("sim", help="SPH ice melting with a particle air model.")


@command.command("scenes")
def scenes_cmd() -> None:
    """List the built-in scenes."""
    from cgstore.sims.sph.scenes import DESCRIPTIONS

    for name, text in DESCRIPTIONS.items():
        click.echo(f"{name:26s} {text}")


memory_budget_option = click.option(
    "--memory-budget",
    type=float,
    default=None,
    metavar="GIB",
    help="Refuse scenes estimated to need more than GIB gibibytes (default 8).",
)


def _dt(value: str | None) -> float | None | str:
    """``--dt``: seconds > 0, ``adaptive`` (the CFL/force/viscous/heat limits) or unset."""
    if value is None:
        return "scene"
    if value.strip().lower() == "adaptive":
        return None
    try:
        dt = float(value)
    except ValueError:
        dt = float("nan")
    if not dt > 0 or dt == float("inf"):
        raise click.BadParameter(f"expected seconds > 0 or 'adaptive', got {value!r}")
    return dt


@command.command("run")
@click.argument("scene")
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--steps", type=int, help="Total number of steps (overrides the scene).")
@click.option("--frame-every", type=int, help="Store a frame every N steps.")
@click.option("--spacing", type=float, help="Particle spacing in m (overrides the scene).")
@click.option(
    "--dt",
    metavar="SECONDS|adaptive",
    help="Fixed time step, or 'adaptive' (min of the acoustic CFL, force, viscous and heat "
    "limits); overrides the scene's solver.dt, which the stored scene records.",
)
@click.option("--group", help="Dataset group (default particles/<scene name>).")
@force_option
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@click.option(
    "--swmr",
    is_flag=True,
    help="HDF5 SWMR: readers open OUT any time (HDF5 1.10 format, needs HDF5 >= 1.10).",
)
@memory_budget_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def run_cmd(
    scene,
    out,
    steps,
    frame_every,
    spacing,
    dt,
    group,
    force,
    no_progress,
    swmr,
    memory_budget,
    as_json,
) -> None:
    """Run SCENE (a built-in name or a .json/.toml file) into the store OUT."""
    from cgstore.sims.sph.run import run_scene
    from cgstore.sims.sph.scenes import load_scene

    sc = load_scene(scene)
    if steps is not None:
        sc["output"]["steps"] = steps
        sc["output"]["t_end"] = None
    if frame_every is not None:
        sc["output"]["frame_every"] = frame_every
    if spacing is not None:
        sc["spacing"] = spacing
    dt = _dt(dt)
    if dt != "scene":
        sc.setdefault("solver", {})["dt"] = dt
    budget = None if memory_budget is None else memory_budget * 2**30
    r = run_scene(
        sc,
        out,
        group=group,
        overwrite=force,
        progress=not no_progress,
        swmr=swmr,
        memory_budget_bytes=budget,
    )
    if as_json:
        import json

        report = {"store": str(r.path), "group": r.group, "frames": r.frames, "steps": r.steps}
        click.echo(json.dumps({**report, "time_s": r.time_s}, indent=2))
        return
    click.echo(f"{r.path}:{r.group}: {r.frames} frames, {r.steps} steps, t = {r.time_s:.6g} s")


@command.command("resume")
@click.argument("store", type=click.Path(exists=True, dir_okay=False))
@click.option("--group", help="Dataset group (default: the store's only one).")
@click.option("--steps", type=int, help="New total number of steps.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@memory_budget_option
def resume_cmd(store, group, steps, no_progress, memory_budget) -> None:
    """Continue the run in STORE from its last complete frame."""
    from cgstore.sims.sph.run import resume_run

    budget = None if memory_budget is None else memory_budget * 2**30
    r = resume_run(store, group, steps=steps, progress=not no_progress, memory_budget_bytes=budget)
    click.echo(f"{r.path}:{r.group}: {r.frames} frames, {r.steps} steps, t = {r.time_s:.6g} s")


@command.command("stats")
@click.argument("store", type=click.Path(exists=True, dir_okay=False))
@click.option("--group", help="Dataset group (default: the store's only one).")
@click.option("--plot", "plot", type=click.Path(dir_okay=False), help="Write a PNG plot.")
@click.option("--axis", type=int, default=0, show_default=True, help="Axis of the surge front.")
@click.option("--json", "as_json", is_flag=True, help="Print the table as JSON (NaN as null).")
@click.option("--csv", "as_csv", is_flag=True, help="Print the table as CSV (empty for NaN).")
def stats_cmd(store, group, plot, axis, as_json, as_csv) -> None:
    """Melt fraction, ice mass, temperatures, surge front and kinetic energy per frame."""
    import numpy as np
    from cgstore.sims.sph.analytics import plot_stats, run_stats

    if as_json and as_csv:
        raise click.UsageError("--json and --csv are exclusive")
    st = run_stats(store, group, axis=axis)
    columns = ("time", "melt_fraction", "ice_mass", "front_position", "kinetic_energy")
    rows = [[float(st[c][i]) for c in columns] for i in range(st.sizes["frame"])]
    plotted = str(plot_stats(st, plot)) if plot else None
    if as_json:
        import json

        table = [
            {
                "frame": i,
                **{c: (v if np.isfinite(v) else None) for c, v in zip(columns, r, strict=True)},
            }
            for i, r in enumerate(rows)
        ]
        click.echo(json.dumps({"store": store, "frames": table, "plot": plotted}, indent=2))
        return
    if as_csv:
        click.echo("frame," + ",".join(f"{c}_{st[c].attrs.get('units', '1')}" for c in columns))
        for i, r in enumerate(rows):
            click.echo(f"{i}," + ",".join(repr(v) if np.isfinite(v) else "" for v in r))
        return
    click.echo("frame  time_s        melt_frac  ice_mass_kg  front_m     kinetic_J")
    for i, vals in enumerate(rows):
        click.echo(
            f"{i:5d}  " + "  ".join(f"{v:11.5g}" if np.isfinite(v) else f"{'-':>11s}" for v in vals)
        )
    if plotted:
        click.echo(f"plot: {plotted}")

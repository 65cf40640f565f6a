"""``cgstore export``: write stored datasets in formats other tools open."""

from __future__ import annotations

import click
from cgstore.tools.options import force_option

command = click.Group("export", help="Export stored datasets (ParaView).")


@command.command("paraview")
@click.argument("store", type=click.Path(exists=True, dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["pvd", "vtkhdf", "xdmf"]),
    default="pvd",
    show_default=True,
    help="pvd: .pvd + .vtp series (every ParaView); vtkhdf: one compressed file "
    "(ParaView >= 5.12); xdmf: XDMF 3 + OUT_frames.h5 (ParaView, meshio).",
)
@click.option("--frames", help="Frames to export, e.g. '0:100:10' or '0,5,-1' (default all).")
@click.option("--group", help="Dataset group (default: the store's only one).")
@click.option("--surfaces", is_flag=True, help="Also build metaball surfaces (particle runs).")
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def paraview_cmd(store, out, fmt, frames, group, surfaces, force, as_json) -> None:
    """Export the particle run or gaze trial in STORE to OUT for ParaView.

    Particle runs and gaze trials (markers, head and gaze vectors, obstacles)
    export to every format. ParaView cannot open the .h5 store itself.
    """
    import json

    from cgstore.formats.paraview import export_paraview

    r = export_paraview(
        store,
        out,
        fmt=fmt,
        group=group,
        frames=frames,
        surfaces=surfaces,
        overwrite=force,
        progress=True,
    )
    if as_json:
        report = {
            "format": fmt,
            "files": [str(f) for f in r.files],
            "frames": r.frames,
            "times": r.times,
        }
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(f"{r.files[0]}: {len(r.frames)} frames ({len(r.files)} files)")

"""``cgstore btf``: generate, compress, decode and preview BTFs."""

from __future__ import annotations

import json

import click
from cgstore.tools.options import force_option, json_option

command = click.Group(
    "btf",
    help="Generate, compress (EM-PCA / eigenspace merging), decode "
    "and preview bidirectional texture functions.",
)


def _indices(text: str | None) -> list[int] | slice | None:
    """``"0,5,9"`` -> list, ``"2:10"`` -> slice, ``None``/``"all"`` -> None."""
    from cgstore.formats.errors import CgstoreError

    if text is None or text == "all":
        return None
    try:
        if ":" in text:
            parts = [int(p) if p else None for p in text.split(":")]
            return slice(*parts)
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise CgstoreError(f"bad index list {text!r}; use e.g. 0,5,9 or 2:10 or all") from None


@command.command("generate")
@click.argument("material_class", metavar="CLASS")
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--size", default=128, show_default=True, help="Texels per side.")
@click.option("--seed", default=0, show_default=True, help="Seed of the material's noise.")
@click.option(
    "--sampling",
    "sampling_name",
    type=click.Choice(["dome1", "ubo2003"]),
    default="dome1",
    show_default=True,
    help="Direction sampling (lights and views).",
)
@click.option("--group", default=None, help="Group name (default btf/<CLASS><SEED>).")
@force_option
@json_option
def generate(
    material_class: str,
    out: str,
    size: int,
    seed: int,
    sampling_name: str,
    group: str | None,
    force: bool,
    as_json: bool,
) -> None:
    """Render a procedural material CLASS (wood, fabric/carpet, stone, leather, metal) as a
    BTF into the new store OUT, block by block."""
    from cgstore.btfstore import sampling
    from cgstore.btfstore.synthesis import generator
    from cgstore.formats.errors import CgstoreError

    dirs = sampling.dome1() if sampling_name == "dome1" else sampling.ubo2003()
    group = group or f"btf/{material_class}{seed:02d}"
    try:
        generator.write_generated(
            out,
            group,
            material_class,
            dirs,
            dirs,
            size=size,
            seed=seed,
            overwrite=force,
            progress=True,
        )
    except ValueError as exc:
        raise CgstoreError(str(exc)) from None
    if as_json:
        info = {"output": out, "group": "/" + group.strip("/"), "class": material_class}
        info.update(lights=len(dirs), views=len(dirs), size=[size, size], seed=seed)
        click.echo(json.dumps(info))
        return
    click.echo(f"wrote {out}:{group} ({len(dirs)} x {len(dirs)} directions, {size} x {size})")


@command.command("compress")
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--group", default=None, help="btf group of IN (default: its only dataset).")
@click.option("--out-group", default=None, help="Group in OUT (default btf_factors/<name>).")
@click.option(
    "--ranks",
    default="200,100,100",
    show_default=True,
    help="Rank per channel group (one value: all groups).",
)
@click.option("--method", type=click.Choice(["empca", "merge"]), default="empca", show_default=True)
@click.option(
    "--layout",
    type=click.Choice(["dfmf", "fmf"]),
    default="dfmf",
    show_default=True,
    help="One factorisation per channel (dfmf) or one for all (fmf).",
)
@click.option(
    "--color-model",
    default="yuv_log",
    show_default=True,
    help="Range reduction before fitting (rgb: none).",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDR",
    help="Dask scheduler address (tcp://HOST:8786); default in-process.",
)
@click.option(
    "--connect-timeout", default=10.0, show_default=True, help="Seconds to wait for the scheduler."
)
@click.option(
    "--tol",
    default=1e-4,
    show_default=True,
    help="EM-PCA: stop early when a pass improves the squared error by less than this.",
)
@click.option(
    "--max-iter",
    default=2,
    show_default=True,
    help="Most EM-PCA iterations (2: <= 1.005x the optimum at the paper's ranks in 4 passes).",
)
@click.option(
    "--float32/--float64",
    "use_float32",
    default=True,
    show_default=True,
    help="dtype of the EM-PCA block products (float32 about 2x faster; sums stay float64).",
)
@click.option("--rows-per-block", default=None, type=int, help="Texel rows per column block.")
@click.option(
    "--scratch-dir",
    default=None,
    type=click.Path(file_okay=False),
    help="Folder for a one-time rechunk when the stored layout calls for one "
    "(default: the temporary folder; on a cluster, IN's folder).",
)
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def compress(
    inp: str,
    out: str,
    group: str | None,
    out_group: str | None,
    ranks: str,
    method: str,
    layout: str,
    color_model: str,
    scheduler: str | None,
    connect_timeout: float,
    tol: float,
    max_iter: int,
    use_float32: bool,
    rows_per_block: int | None,
    scratch_dir: str | None,
    force: bool,
    as_json: bool,
) -> None:
    """Compress the BTF in IN into truncated SVD factors (btf_factors) in OUT.

    Any stored layout is read without re-decompressing chunks: in chunk-aligned
    blocks or bands, or after one rechunk into a scratch copy, whichever is
    cheaper (the output says which)."""
    import json
    import sys

    from cgstore.btfstore.factorize.compress import compress_btf
    from cgstore.btfstore.factorize.distributed import connect

    options: dict = {"tol": tol, "max_iter": max_iter} if method == "empca" else {}
    if method == "empca":
        options["compute_dtype"] = "float32" if use_float32 else "float64"
    if scratch_dir is not None:
        options["scratch_dir"] = scratch_dir

    def on_pass(event: str) -> None:
        if sys.stderr.isatty():
            click.echo(f"\r{event}   ", err=True, nl=False)

    with connect(scheduler, timeout_s=connect_timeout) as runner:
        report = compress_btf(
            inp,
            group,
            out,
            out_group,
            ranks=ranks,
            method=method,
            layout=layout,
            color_model=None if color_model == "rgb" else color_model,
            scheduler=runner,
            rows_per_block=rows_per_block,
            overwrite=force,
            on_pass=on_pass,
            **options,
        )
    if sys.stderr.isatty():
        click.echo("", err=True)
    if as_json:
        click.echo(json.dumps(report.as_dict(), indent=2))
        return
    click.echo(f"wrote {report.output}:{report.group} ({method}, {layout})")
    plan = report.read_plan or {}
    click.echo(f"read plan: {plan.get('mode', '?')} ({plan.get('reason', '')})")
    click.echo("| channels | rank | rel. projection error | passes | converged | s |")
    click.echo("|---|---|---|---|---|---|")
    for g in report.groups:
        click.echo(
            f"| {'+'.join(g.channels)} | {g.rank} | {g.relative_error:.4e} | {g.passes} | "
            f"{g.converged} | {g.seconds:.1f} |"
        )


@command.command("decode")
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--group", default=None, help="btf_factors group of IN.")
@click.option("--out-group", default=None, help="btf group in OUT (default btf/<name>).")
@click.option("--lights", default=None, help="Light indices: 0,5,9 or 2:10 (default all).")
@click.option("--views", default=None, help="View indices (default all).")
@click.option("--region", default=None, help="Texels x0,y0,w,h (default all).")
@click.option("--components", default=None, type=int, help="Use the first K components.")
@force_option
@json_option
def decode(
    inp: str,
    out: str,
    group: str | None,
    out_group: str | None,
    lights: str | None,
    views: str | None,
    region: str | None,
    components: int | None,
    force: bool,
    as_json: bool,
) -> None:
    """Decode (a subset of) compressed factors in IN into a btf dataset in OUT (new or existing).
    Only the rows, tiles and components the request touches are read."""
    from cgstore.formats import store
    from cgstore.formats.btf_decode import decoded_btf

    group = store.resolve_group(inp, group)
    ds = decoded_btf(inp, group, _indices(lights), _indices(views), region, components)
    out_group = out_group or "btf/" + group.rsplit("/", 1)[-1]
    written = store.write_dataset(
        out, out_group, ds, if_exists="replace_group" if force else "fail"
    )
    shape = tuple(int(n) for n in ds.reflectance.shape)
    if as_json:
        info = {"output": out, "group": written, "shape": shape}
        info["channel"] = [str(c) for c in ds["channel"].values]
        click.echo(json.dumps(info))
        return
    click.echo(f"wrote {out}:{written} {shape}")


@command.command("preview")
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("png", type=click.Path(dir_okay=False))
@click.option("--group", default=None, help="btf or btf_factors group of IN.")
@click.option("--pairs", default=None, help="(light,view) pairs: 0-0,0-50,10-75.")
@click.option("--texel", default="0,0", show_default=True, help="Texel Y,X of the ABRDF image.")
@click.option("--exposure", default=1.0, show_default=True)
@force_option
@json_option
def preview(
    inp: str,
    png: str,
    group: str | None,
    pairs: str | None,
    texel: str,
    exposure: float,
    force: bool,
    as_json: bool,
) -> None:
    """Write PNG: images for chosen (light, view) pairs and one texel's ABRDF (light x view)."""
    from cgstore.btfstore.preview import write_preview
    from cgstore.formats.errors import CgstoreError

    try:
        pair_list = (
            [tuple(int(v) for v in p.split("-")) for p in pairs.split(",")] if pairs else None
        )
        ty, tx = (int(v) for v in texel.split(","))
    except ValueError:
        raise CgstoreError("use --pairs L-V,L-V and --texel Y,X with integers") from None
    write_preview(
        inp, group, png, pairs=pair_list, texel=(ty, tx), exposure=exposure, overwrite=force
    )
    if as_json:
        click.echo(json.dumps({"output": png, "pairs": pair_list, "texel": [ty, tx]}))
        return
    click.echo(f"wrote {png}")


def _attach_topic_commands() -> None:
    """Attach the ``commands`` lists of ``tools/btf_<topic>.py`` modules (e.g. sparse, enlarge).

    Those modules import only ``click`` at top level, so this stays cheap.
    """
    import importlib
    import pkgutil

    from cgstore import tools

    for info in sorted(pkgutil.iter_modules(tools.__path__), key=lambda i: i.name):
        if info.name.startswith("btf_") and not info.name.endswith("_cmd"):
            module = importlib.import_module(f"cgstore.tools.{info.name}")
            for cmd in getattr(module, "commands", ()):
                command.add_command(cmd)


_attach_topic_commands()

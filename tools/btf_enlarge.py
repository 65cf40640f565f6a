"""``cgstore btf enlarge``: complete a large BTF from a fully measured sample region.

Attached to the ``btf`` group by ``tools/btf_cmd.py`` (``commands = [enlarge]``).
"""

from __future__ import annotations

import click
from cgstore.tools.options import force_option


@click.command("enlarge")
@click.argument("store", type=click.Path(dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
@click.option(
    "--group",
    default=None,
    help="BTF group of STORE: a btf or a btf_factors dataset (e.g. what `cgstore convert` makes "
    "of a Bonn DFMF/FMF file); default: its only dataset.",
)
@click.option(
    "--sample-region",
    required=True,
    metavar="X0,Y0,W,H",
    help="Fully measured region S, in texels.",
)
@click.option(
    "--target-region",
    default=None,
    metavar="X0,Y0,W,H",
    help="Region to reconstruct (default: the whole stored BTF).",
)
@click.option(
    "--constraints",
    type=click.Choice(["top", "random10", "mean"]),
    default="top",
    show_default=True,
    help="Constraint images: top light/top view, top + 9 random pairs, or the mean colour image.",
)
@click.option("--rank", default=64, show_default=True, help="Components of the sample SVD.")
@click.option(
    "--lam",
    "lam",
    default=None,
    type=float,
    help="Constraint weight lambda (default 20000 x views / 22801: 20000 for Dome I).",
)
@click.option("--neighbourhood", default=8, show_default=True, help="Neighbourhood size [ABRDFs].")
@click.option("--max-iter", default=8, show_default=True, help="Most EM iterations per level.")
@click.option("--qp-iter", default=5, show_default=True, help="Most synthesis + QP iterations.")
@click.option(
    "--robust-exponent",
    default=0.8,
    show_default=True,
    type=click.FloatRange(0, 2, min_open=True),
    help="Kwatra et al.'s r of sum ||x_p - z_p||^r in texture optimisation (2: least squares).",
)
@click.option(
    "--statistics",
    type=click.Choice(["full", "subset"]),
    default="full",
    show_default=True,
    help="Statistical synthesis: the Portilla-Simoncelli statistics, or subband histograms only.",
)
@click.option(
    "--final",
    type=click.Choice(["synthesis", "qp"]),
    default="synthesis",
    show_default=True,
    help="Result: Algorithm 1's R' (the last statistical synthesis) or the last QP solution.",
)
@click.option(
    "--mean-colour",
    type=click.Choice(["average", "sum", "coded"]),
    default="average",
    show_default=True,
    help="Mean colour image (--constraints mean): the text's average over the lights in linear "
    "RGB, Eq. 10's sum, or the average of the coded images (consistent with the QP's rows).",
)
@click.option("--seed", default=0, show_default=True, help="Seed of every random choice.")
@click.option("--out-group", default=None, help="btf_factors group in OUT.")
@force_option
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Report every level and iteration on stderr (default: when stderr is a terminal).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the run summary as JSON.")
def enlarge(
    store: str,
    out: str,
    group: str | None,
    sample_region: str,
    target_region: str | None,
    constraints: str,
    rank: int,
    lam: float | None,
    neighbourhood: int,
    max_iter: int,
    qp_iter: int,
    robust_exponent: float,
    statistics: str,
    final: str,
    mean_colour: str,
    seed: int,
    out_group: str | None,
    force: bool,
    progress: bool | None,
    as_json: bool,
) -> None:
    """Synthesise the BTF of the target region of STORE from its sample region and a few
    constraint images (Steinhausen et al., Algorithm 1); write btf_factors to OUT."""
    import json
    import sys

    from cgstore.btfstore.enlarge.pipeline import enlarge_btf

    show = sys.stderr.isatty() if progress is None else progress

    def report(message: str) -> None:
        click.echo(message, err=True)

    result = enlarge_btf(
        store,
        group,
        sample_region,
        out,
        out_group,
        constraints=constraints,
        target_region=target_region,
        rank=rank,
        lam=lam,
        neighbourhood=neighbourhood,
        max_iter=max_iter,
        max_qp_iter=qp_iter,
        robust_exponent=robust_exponent,
        statistics=statistics,
        final=final,
        mean_colour=mean_colour,
        seed=seed,
        overwrite=force,
        progress=report if show else None,
    )
    summary = result.summary()
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    click.echo(
        f"wrote {result.output}:{result.group} (target {summary['target_region']}, "
        f"{constraints}, rank {summary['rank']}, lambda {summary['lambda']:g})"
    )
    click.echo(
        f"levels: {', '.join(str(lv['iterations']) for lv in summary['levels'])} iterations; "
        f"synthesis + QP: {summary['qp_iterations']} "
        f"({'converged' if summary['qp_converged'] else 'not converged'}); "
        f"max constraint residual {summary['final_constraint_residual']:.2e} ({final}); "
        f"{summary['seconds']['total']:.1f} s"
    )
    mem = summary["memory"]
    click.echo(
        f"read {mem['source_kind']} in {mem['read_blocks']} blocks, largest "
        f"{mem['largest_read_bytes'] / 2**20:.1f} MiB (whole BTF decoded: "
        f"{mem['decoded_bytes'] / 2**20:.1f} MiB); peak RSS {mem['peak_rss_bytes'] / 2**20:.0f} MiB"
    )


commands = [enlarge]

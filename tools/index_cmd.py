"""``cgstore index``: build, query and evaluate a cross-domain image-retrieval index."""

from __future__ import annotations

import click
from cgstore.tools.options import force_option

command = click.Group(
    "index", help="Image-retrieval indexes with visual attention (de Melo et al.)."
)


@command.command("build")
@click.argument("paths", nargs=-1, required=True, type=click.Path(), metavar="IMAGES... OUT.h5")
@click.option(
    "--descriptors",
    default="spsift,gist,nhog",
    show_default=True,
    help="Comma-separated: spsift, gist, nhog, fhog.",
)
@click.option(
    "--saliency", type=click.Choice(["gbvs", "spectral"]), default="gbvs", show_default=True
)
@click.option("--words", type=int, default=400, show_default=True, help="Vocabulary size.")
@click.option("--image-size", type=int, default=200, show_default=True)
@click.option("--labels", "labels_csv", type=click.Path(), help="CSV with path,label[,domain].")
@click.option("--distractors", multiple=True, type=click.Path(), help="Folder of distractors.")
@click.option("--workers", type=int, default=None, help="Worker processes (default: CPUs).")
@click.option("--float16", is_flag=True, help="Store descriptors as float16.")
@click.option("--compression", default="gzip:4", show_default=True, help="gzip[:N], lzf, none.")
@click.option("--seed", type=int, default=0, show_default=True, help="Vocabulary seed.")
@force_option
def build_cmd(
    paths,
    descriptors,
    saliency,
    words,
    image_size,
    labels_csv,
    distractors,
    workers,
    float16,
    compression,
    seed,
    force,
) -> None:
    """Index IMAGES... (files or domain/class/file folders) into OUT.h5 (the last path)."""
    from cgstore.formats.errors import StoreError
    from cgstore.retrieval.describe import Parameters
    from cgstore.retrieval.index import build_index

    if len(paths) < 2:
        raise StoreError("give one or more image files or folders and then the OUT.h5 store")
    *inputs, out = paths
    params = Parameters(
        image_size=image_size,
        descriptors=tuple(d.strip() for d in descriptors.split(",") if d.strip()),
        saliency=saliency,
        words=words,
        vocab_seed=seed,
        dtype="float16" if float16 else "float32",
    )
    report = build_index(
        inputs,
        out,
        params=params,
        labels_csv=labels_csv,
        distractors=distractors,
        workers=workers,
        compression=compression,
        force=force,
        progress=True,
    )
    for _path, reason in report.failed:
        click.echo(f"skipped unreadable image: {reason}", err=True)
    rate = f"{report.images_per_second:.2f} images/s" if report.new else "nothing new to index"
    click.echo(
        f"{out}: {report.indexed} images indexed ({report.new} new, {report.skipped} already "
        f"there, {len(report.failed)} unreadable) in {report.seconds:.1f} s ({rate})"
    )


@command.command("query")
@click.argument("store", type=click.Path())
@click.argument("image", type=click.Path())
@click.option("-k", "k", type=int, default=10, show_default=True)
@click.option(
    "--descriptor",
    type=click.Choice(["nhog", "gist", "spsift", "fhog"]),
    default="nhog",
    show_default=True,
)
@click.option("--va/--no-va", default=False, help="Weight by the query's saliency (VA-*).")
@click.option("--threshold", type=float, default=None, help="Override T of Algorithm 1.")
@click.option("--html", "html_path", type=click.Path(), help="Write an HTML contact sheet.")
@click.option("--png", "png_path", type=click.Path(), help="Write a PNG contact sheet.")
@click.option("--group", default="descriptors", show_default=True)
@click.option("--scheduler", default=None, help="Dask scheduler address: sharded search there.")
@click.option("--shards", type=int, default=4, show_default=True, help="Shards with --scheduler.")
def query_cmd(
    store, image, k, descriptor, va, threshold, html_path, png_path, group, scheduler, shards
) -> None:
    """Rank the images of STORE by similarity to IMAGE."""
    from pathlib import Path

    from cgstore.retrieval.query import contact_sheet_html, contact_sheet_png, query_image

    result = query_image(
        store,
        image,
        descriptor=descriptor,
        va=va,
        k=k,
        threshold=threshold,
        group=group,
        scheduler=scheduler,
        shards=shards,
    )
    order = "distance, ascending" if result.metric != "intersection" else "intersection, descending"
    click.echo(f"{'rank':>4}  {'score':>12}  label / domain / source   ({result.metric}: {order})")
    me = Path(image).resolve()
    for r, (s, lab, dom, src) in enumerate(
        zip(result.scores, result.labels, result.domains, result.sources, strict=True), 1
    ):
        itself = "   (the query image itself)" if Path(src).resolve() == me else ""
        click.echo(f"{r:>4}  {s:12.5g}  {lab} / {dom} / {src}{itself}")
    if html_path:
        contact_sheet_html(result, html_path)
        click.echo(f"wrote {html_path}")
    if png_path:
        contact_sheet_png(result, png_path)
        click.echo(f"wrote {png_path}")


@command.command("evaluate")
@click.argument("store", type=click.Path())
@click.option(
    "--query-domain",
    "query_domains",
    multiple=True,
    help="Domain(s) whose images are the queries (default: all).",
)
@click.option("-k", "ks", default="10,30", show_default=True, help="Comma-separated cut-offs.")
@click.option("--methods", default=None, help="Comma-separated, e.g. nhog,va-nhog.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of tables.")
@click.option("--group", default="descriptors", show_default=True)
def evaluate_cmd(store, query_domains, ks, methods, as_json, group) -> None:
    """Precision@k and AP@k of every method, queries from each domain (paper protocol)."""
    import json
    from dataclasses import asdict

    from cgstore.formats.errors import CgstoreError
    from cgstore.retrieval.evaluate import evaluate_index, format_table

    try:
        cut = tuple(int(x) for x in ks.split(",") if x.strip())
    except ValueError:
        raise CgstoreError(
            f"-k expects comma-separated integers such as 10,30; got {ks!r}"
        ) from None
    if not cut or min(cut) < 1:
        raise CgstoreError(f"-k expects positive cut-offs, got {ks!r}")
    rows = evaluate_index(
        store,
        group=group,
        query_domains=tuple(query_domains) or None,
        ks=cut,
        methods=tuple(m.strip() for m in methods.split(",")) if methods else None,
    )
    if as_json:
        click.echo(json.dumps([asdict(r) for r in rows], indent=1))
    else:
        click.echo(format_table(rows, cut))

"""``cgstore index``: build, query and evaluate a cross-domain image-retrieval index."""

from __future__ import annotations

import json

import click
from cgstore.tools.options import force_option

command = click.Group(
    "index", help="Image-retrieval indexes with visual attention (de Melo et al.)."
)

_JSON_HELP = "Print one JSON document (for scripts) instead of text."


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
@click.option(
    "--hog-grid",
    type=click.Choice(["vlfeat", "voc"]),
    default="vlfeat",
    show_default=True,
    help="HOG cells: vl_hog's 25 x 25 at 200 px (the paper's) or voc/dlib's 23 x 23.",
)
@click.option("--image-size", type=int, default=200, show_default=True)
@click.option("--labels", "labels_csv", type=click.Path(), help="CSV with path,label[,domain].")
@click.option("--distractors", multiple=True, type=click.Path(), help="Folder of distractors.")
@click.option("--workers", type=int, default=None, help="Worker processes (default: CPUs).")
@click.option(
    "--float16",
    is_flag=True,
    help="Store descriptors as float16 (as uint16 bits: half the size; netCDF-C and h5py "
    "see integers, only cgstore decodes them).",
)
@click.option("--compression", default="gzip:4", show_default=True, help="gzip[:N], lzf, none.")
@click.option("--seed", type=int, default=0, show_default=True, help="Vocabulary seed.")
@force_option
@click.option(
    "--strict", is_flag=True, help="Refuse images with no structure (constant, all black, tiny)."
)
@click.option("--json", "as_json", is_flag=True, help=_JSON_HELP)
def build_cmd(
    paths,
    descriptors,
    saliency,
    words,
    hog_grid,
    image_size,
    labels_csv,
    distractors,
    workers,
    float16,
    compression,
    seed,
    force,
    strict,
    as_json,
) -> None:
    """Index IMAGES... (files or domain/class/file folders) into OUT.h5 (the last path)."""
    from cgstore.formats.errors import ParameterError
    from cgstore.retrieval.describe import Parameters
    from cgstore.retrieval.index import build_index

    if len(paths) < 2:
        raise ParameterError("give one or more image files or folders and then the OUT.h5 store")
    *inputs, out = paths
    params = Parameters(
        image_size=image_size,
        descriptors=tuple(d.strip() for d in descriptors.split(",") if d.strip()),
        saliency=saliency,
        words=words,
        hog_grid=hog_grid,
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
        strict=strict,
        progress=not as_json,
    )
    if as_json:
        doc = {
            "store": str(out),
            "indexed": report.indexed,
            "new": report.new,
            "skipped": report.skipped,
            "seconds": report.seconds,
            "images_per_second": report.images_per_second,
            "unreadable": [{"path": p, "reason": r} for p, r in report.failed],
            "no_structure": [{"path": p, "reason": r} for p, r in report.no_structure],
        }
        click.echo(json.dumps(doc, indent=1))
        return
    for _path, reason in report.failed:
        click.echo(f"skipped unreadable image: {reason}", err=True)
    for path, reason in report.no_structure:
        click.echo(
            f"warning: {path}: {reason} image, no structure to describe "
            "(indexed, marked in 'structure'; --strict refuses it)",
            err=True,
        )
    rate = f"{report.images_per_second:.2f} images/s" if report.new else "nothing new to index"
    click.echo(
        f"{out}: {report.indexed} images indexed ({report.new} new, {report.skipped} already "
        f"there, {len(report.failed)} unreadable, {len(report.no_structure)} without structure) "
        f"in {report.seconds:.1f} s ({rate})"
    )


@command.command("query")
@click.argument("store", type=click.Path())
@click.argument("image", type=click.Path())
@click.option("-k", "k", type=click.IntRange(min=1), default=10, show_default=True)
@click.option(
    "--descriptor",
    type=click.Choice(["nhog", "gist", "spsift", "fhog"]),
    default="nhog",
    show_default=True,
)
@click.option("--va/--no-va", default=False, help="Weight by the query's saliency (VA-*).")
@click.option("--threshold", type=float, default=None, help="Override T of Algorithm 1.")
@click.option("--exclude-self", is_flag=True, help="Leave out indexed copies of IMAGE itself.")
@click.option("--strict", is_flag=True, help="Refuse a query image with no structure.")
@click.option("--html", "html_path", type=click.Path(), help="Write an HTML contact sheet.")
@click.option("--png", "png_path", type=click.Path(), help="Write a PNG contact sheet.")
@click.option("--group", default="descriptors", show_default=True)
@click.option("--scheduler", default=None, help="Dask scheduler address: sharded search there.")
@click.option("--shards", type=int, default=4, show_default=True, help="Shards with --scheduler.")
@click.option("--json", "as_json", is_flag=True, help=_JSON_HELP)
def query_cmd(
    store,
    image,
    k,
    descriptor,
    va,
    threshold,
    exclude_self,
    strict,
    html_path,
    png_path,
    group,
    scheduler,
    shards,
    as_json,
) -> None:
    """Rank the images of STORE by similarity to IMAGE."""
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
        exclude_self=exclude_self,
        strict=strict,
    )
    if html_path:
        contact_sheet_html(result, html_path)
    if png_path:
        contact_sheet_png(result, png_path)
    if as_json:
        doc = {
            "query": str(image),
            "descriptor": descriptor,
            "va": va,
            "metric": result.metric,
            "structure": result.structure,
            "excluded_self": result.excluded_self,
            "results": [
                {
                    "rank": r,
                    "score": float(s),
                    "index": int(i),
                    "label": lab,
                    "domain": dom,
                    "source": src,
                    "is_query": me,
                }
                for r, (s, i, lab, dom, src, me) in enumerate(
                    zip(
                        result.scores,
                        result.indices,
                        result.labels,
                        result.domains,
                        result.sources,
                        result.is_self,
                        strict=True,
                    ),
                    1,
                )
            ],
            "wrote": [p for p in (html_path, png_path) if p],
        }
        click.echo(json.dumps(doc, indent=1))
        return
    if result.structure:
        click.echo(
            f"warning: {image}: {result.structure} image, no structure to describe: "
            "the ranking is arbitrary (--strict refuses it)",
            err=True,
        )
    order = "distance, ascending" if result.metric != "intersection" else "intersection, descending"
    click.echo(f"{'rank':>4}  {'score':>12}  label / domain / source   ({result.metric}: {order})")
    for r, (s, lab, dom, src, me) in enumerate(
        zip(
            result.scores,
            result.labels,
            result.domains,
            result.sources,
            result.is_self,
            strict=True,
        ),
        1,
    ):
        itself = "   (the query image itself)" if me else ""
        click.echo(f"{r:>4}  {s:12.5g}  {lab} / {dom} / {src}{itself}")
    if result.excluded_self:
        click.echo(f"({result.excluded_self} indexed copy of the query left out: --exclude-self)")
    for p in (html_path, png_path):
        if p:
            click.echo(f"wrote {p}")


@command.command("evaluate")
@click.argument("store", type=click.Path())
@click.option(
    "--query-domain",
    "query_domains",
    multiple=True,
    help="Domain(s) whose images are the queries (default: all).",
)
@click.option(
    "--target-domain",
    "target_domains",
    multiple=True,
    help="Rank only images of these domain(s) (distractors stay).",
)
@click.option("--cross-domain", is_flag=True, help="Rank no image of the query's own domain.")
@click.option("-k", "ks", default="10,30", show_default=True, help="Comma-separated cut-offs.")
@click.option("--methods", default=None, help="Comma-separated, e.g. nhog,va-nhog.")
@click.option(
    "--ap-normalisation",
    type=click.Choice(["R", "min(k,R)", "hits"]),
    default="R",
    show_default=True,
    help="Divisor of AP@k: all relevant (trec_eval map_cut), min(k, R), or relevant retrieved.",
)
@click.option(
    "--duplicates",
    type=click.Choice(["keep", "report", "collapse"]),
    default="keep",
    show_default=True,
    help="Near-duplicate groups (one picture, several images): ignore, count, or count once.",
)
@click.option(
    "--duplicate-ratio",
    type=click.FloatRange(min=0),
    default=0.25,
    show_default=True,
    help="Near-duplicate link: distance below this x the domain's median distance.",
)
@click.option(
    "--confidence",
    type=click.FloatRange(0, 1, min_open=True, max_open=True),
    default=0.95,
    show_default=True,
    help="Bootstrap interval coverage.",
)
@click.option(
    "--resamples",
    type=click.IntRange(min=100),
    default=10_000,
    show_default=True,
    help="Bootstrap and randomisation-test resamples.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Resampling seed.")
@click.option("--per-query", is_flag=True, help="With --json: include every query's values.")
@click.option("--json", "as_json", is_flag=True, help=_JSON_HELP)
@click.option("--group", default="descriptors", show_default=True)
def evaluate_cmd(
    store,
    query_domains,
    target_domains,
    cross_domain,
    ks,
    methods,
    ap_normalisation,
    duplicates,
    duplicate_ratio,
    confidence,
    resamples,
    seed,
    per_query,
    as_json,
    group,
) -> None:
    """P@k and AP@k per query domain and method with intervals, and VA-vs-plain tests."""
    from cgstore.formats.errors import ParameterError
    from cgstore.retrieval.evaluate import evaluate

    try:
        cut = tuple(int(x) for x in ks.split(",") if x.strip())
    except ValueError:
        raise ParameterError(
            f"-k expects comma-separated integers such as 10,30; got {ks!r}"
        ) from None
    if not cut or min(cut) < 1:
        raise ParameterError(f"-k expects positive cut-offs, got {ks!r}")
    result = evaluate(
        store,
        group=group,
        query_domains=tuple(query_domains) or None,
        ks=cut,
        methods=tuple(m.strip() for m in methods.split(",")) if methods else None,
        target_domains=tuple(target_domains) or None,
        exclude_query_domain=cross_domain,
        duplicates=duplicates,
        duplicate_ratio=duplicate_ratio,
        ap_normalisation=ap_normalisation,
        confidence=confidence,
        n_resamples=resamples,
        seed=seed,
    )
    if as_json:
        click.echo(json.dumps(result.to_json(per_query=per_query), indent=1))
    else:
        click.echo(result.to_markdown())

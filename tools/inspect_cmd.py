"""``cgstore inspect``: a store's tree, variables, chunks, compression and schema status."""

from __future__ import annotations

import click


@click.command("inspect")
@click.argument("file", type=click.Path())
@click.argument("group", required=False)
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--stats", is_flag=True, help="Also compute min/max/mean/NaN count (reads all data).")
def command(file: str, group: str | None, as_json: bool, stats: bool) -> None:
    """Show the datasets of FILE (or only GROUP): kind, version, dims, variables,
    chunks, compression ratio, attributes and schema problems.

    Exits with 1 when a dataset violates its schema.
    """
    import json

    from cgstore.formats.errors import SchemaError
    from cgstore.formats.inspect import describe_store, format_report
    from cgstore.formats.schemas import summarize

    report = describe_store(file, group, stats=stats, progress=True)
    if as_json:
        click.echo(json.dumps(report, indent=2, default=str))
    else:
        click.echo(format_report(report))
    if not report["valid"]:
        problems = [p for g in report["groups"] for p in g["problems"]]
        raise SchemaError(summarize(problems))

"""``cgstore validate``: check every dataset of a store against its schema."""

from __future__ import annotations

import click


@click.command("validate")
@click.argument("file", type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def command(file: str, as_json: bool) -> None:
    """Check every dataset of FILE against the schema of its kind (exit 1 on a violation)."""
    from cgstore.formats.inspect import validate_store

    report = validate_store(file)
    if as_json:
        import json

        click.echo(json.dumps(report, indent=2, default=str))
        return
    for g in report["groups"]:
        click.echo(f"{g['path']}: {g['kind']} v{g['version']} ok")

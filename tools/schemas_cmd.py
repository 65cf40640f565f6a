"""``cgstore schemas``: print the schema declarations as markdown."""

from __future__ import annotations

import click


@click.command("schemas")
@click.argument("kind", required=False)
def command(kind: str | None) -> None:
    """Print the schema of KIND (or of every kind) as markdown: dimensions,
    variables with dtypes and units, attributes and default chunks."""
    from cgstore.formats.schemas import SCHEMAS, get_schema
    from cgstore.formats.schemas._docs import schema_markdown

    kinds = [get_schema(kind)] if kind else list(SCHEMAS.values())
    click.echo("\n".join(schema_markdown(s) for s in kinds))

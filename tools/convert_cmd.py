"""``cgstore convert``: between cgstore stores and every registered format."""

from __future__ import annotations

import click
from cgstore.tools.options import force_option


def _parse_options(items: tuple[str, ...]) -> dict[str, object]:
    """``KEY=VALUE`` strings to a dict; values are JSON where they parse, else strings."""
    import json

    from cgstore.formats.errors import CgstoreError

    options: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CgstoreError(f"bad --option {item!r}; expected KEY=VALUE")
        try:
            options[key.strip()] = json.loads(value)
        except ValueError:
            options[key.strip()] = value
    return options


class _FormatHelp(click.Command):
    def format_epilog(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        from cgstore.formats.registry import formats

        rows = []
        for name, fmt in formats().items():
            modes = ("r" if fmt.read else "-") + ("w" if fmt.write else "-")
            rows.append((f"{name} ({modes})", f"{fmt.description} [{' '.join(fmt.extensions)}]"))
        with formatter.section("Formats"):
            formatter.write_dl(rows)


@click.command("convert", cls=_FormatHelp)
@click.argument("source", type=click.Path())
@click.argument("target", type=click.Path())
@click.option("--from", "from_format", help="Input format (default: detected from content).")
@click.option("--to", "to_format", help="Output format (default: from the extension).")
@click.option("--group", "groups", multiple=True, help="Only this dataset group (repeatable).")
@click.option("--chunks", help="Chunk lengths, e.g. light=1,view=1,y=64,x=64.")
@click.option("--compression", help="gzip[:LEVEL][:noshuffle], lzf or none (default gzip:4).")
@click.option(
    "--option",
    "options",
    multiple=True,
    metavar="KEY=VALUE",
    help="Reader option (repeatable), e.g. kind=btf or image_origin=bottom-left.",
)
@click.option(
    "--write-option",
    "write_options",
    multiple=True,
    metavar="KEY=VALUE",
    help="Writer option (repeatable), e.g. scalar_size=2 for a DFMF file.",
)
@click.option(
    "--eye",
    "eye",
    multiple=True,
    type=click.Path(exists=True, dir_okay=False),
    help="Eye-tracker recording to merge into a motion-capture trial.",
)
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def command(
    source: str,
    target: str,
    from_format: str | None,
    to_format: str | None,
    groups: tuple[str, ...],
    chunks: str | None,
    compression: str | None,
    options: tuple[str, ...],
    write_options: tuple[str, ...],
    eye: tuple[str, ...],
    force: bool,
    as_json: bool,
) -> None:
    """Convert SOURCE to TARGET: re-chunk, re-compress, subset groups or change format.

    The write is atomic, and TARGET is never overwritten without --force.
    """
    from cgstore.formats.convert import convert

    opts = _parse_options(options)
    if eye:
        opts["eye"] = list(eye) if len(eye) > 1 else eye[0]
    written = convert(
        source,
        target,
        from_format=from_format,
        to_format=to_format,
        groups=list(groups),
        chunks=chunks,
        compression=compression,
        overwrite=force,
        read_options=opts,
        progress=True,
    )
    if as_json:
        import json

        click.echo(json.dumps({"target": target, **written}, indent=2))
    else:
        click.echo(f"wrote {target} ({written['format']}): {', '.join(written['groups'])}")

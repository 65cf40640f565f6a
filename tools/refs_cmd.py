"""``cgstore refs``: virtual Zarr references to an HDF5 store (open it where it is published)."""

from __future__ import annotations

import click
from cgstore.tools.options import force_option


@click.group("refs")
def command() -> None:
    """Kerchunk reference files: open a published HDF5 store lazily, chunk by chunk."""


@command.command("make")
@click.argument("store", type=click.Path(exists=True, dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--url", help="Where readers find STORE (e.g. http://host/db.h5); default STORE.")
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def make(store: str, out: str, url: str | None, force: bool, as_json: bool) -> None:
    """Write references to every dataset of STORE into OUT (JSON).

    Then ``xarray.open_dataset(OUT, group=..., engine="cgstore")`` reads the
    store at URL with range requests, validated and decoded.
    """
    import os

    from cgstore.formats.errors import StoreError
    from cgstore.formats.references import list_datasets, make_references

    if os.path.exists(out) and not force:
        raise StoreError(f"{out}: already exists; pass --force to replace it")
    refs = make_references(store, out, url=url)
    groups = [i.group for i in list_datasets(out)]
    if as_json:
        import json

        click.echo(
            json.dumps(
                {"out": out, "url": url or store, "groups": groups, "references": len(refs["refs"])}
            )
        )
    else:
        click.echo(
            f"wrote {out}: {len(refs['refs'])} references to {url or store} ({', '.join(groups)})"
        )

"""``cgstore demo``: build a small store with one dataset of every kind and show it."""

from __future__ import annotations

import click


@click.command("demo")
@click.option(
    "--out",
    "out_dir",
    default="cgstore-demo",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Folder to write the demo store into.",
)
@click.option("--seed", default=0, show_default=True, help="Seed of the generated data.")
def command(out_dir: str, seed: int) -> None:
    """Write OUT/demo.h5 with a BTF, its factors and basis, particle trajectories, a gaze
    trial and a descriptor index, print its inspect report and what to try next."""
    from pathlib import Path

    from cgstore.formats import store
    from cgstore.formats.inspect import describe_store, format_report
    from cgstore.formats.samples import sample_store_datasets

    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "demo.h5"
    click.echo(f"building {path} ...", err=True)
    store.write_datasets(path, sample_store_datasets(seed), if_exists="replace_file", progress=True)
    click.echo(format_report(describe_store(path)))
    click.echo(
        "\nnext:\n"
        f"  python -c \"import xarray as xr; print(xr.open_datatree('{path}', "
        "engine='cgstore'))\"\n"
        f"  python -c \"import xarray as xr; ds = xr.open_dataset('{path}', "
        "group='btf/sample', engine='cgstore', chunks={}); print(ds.reflectance)\"\n"
        f"  cgstore inspect {path} btf/sample --stats\n"
        f"  cgstore convert {path} {folder / 'btf_only.h5'} --group btf --chunks y=16,x=16 "
        "--force\n"
        f"  ncdump -h {path}"
    )

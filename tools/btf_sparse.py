"""``cgstore btf fit-basis | plan | reconstruct``: sparse BTF acquisition (Den Brok et al.).

The commands are attached to the ``btf`` group from ``commands``.
"""

from __future__ import annotations

import click
from cgstore.tools.options import force_option


def _echo_json(data: object) -> None:
    import json

    click.echo(json.dumps(data, indent=2, default=float))


@click.command("fit-basis")
@click.argument("db", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--cluster", required=True, help="Material class to fit (e.g. leather).")
@click.option(
    "--patch", "patch", default=1, show_default=True, help="ABTF patch size p (1: ABRDFs)."
)
@click.option(
    "--fit-stride",
    default=None,
    type=int,
    help="Step between training patch origins (default p: no overlap, as the paper; "
    "1: every patch, for crops holding fewer patches than the material ranks).",
)
@click.option("--rank", default=2048, show_default=True, help="Basis vectors per channel.")
@click.option(
    "--material-ranks",
    default="200,100,100",
    show_default=True,
    help="Per-material components per coded channel (one value for all).",
)
@click.option("--color-model", default="yuv_log", show_default=True, help="Range reduction.")
@click.option(
    "--unlabelled",
    is_flag=True,
    help="Treat materials without a material_class attribute as members of --cluster.",
)
@click.option("--holdout", default=0, show_default=True, help="Materials per class left out.")
@click.option("-o", "--out", default=None, help="Basis store (default <cluster>_p<P>_basis.h5).")
@click.option("--scheduler", default=None, help="Dask scheduler address (default in-process).")
@click.option("--rows-per-block", default=None, type=int, help="Texel rows per block.")
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def fit_basis(
    db: tuple[str, ...],
    cluster: str,
    patch: int,
    fit_stride: int | None,
    rank: int,
    material_ranks: str,
    color_model: str,
    unlabelled: bool,
    holdout: int,
    out: str | None,
    scheduler: str | None,
    rows_per_block: int | None,
    force: bool,
    as_json: bool,
) -> None:
    """Fit a cluster's eigen-ABRDF (--patch 1) or eigen-ABTF basis from the stores DB...

    DB holds btf or btf_factors materials (`cgstore convert` makes a btf_factors store of
    a Bonn DFMF/FMF file); factors are decoded block by block, never whole."""
    from cgstore.btfstore.factorize.compress import parse_ranks
    from cgstore.btfstore.factorize.distributed import connect
    from cgstore.btfstore.sparse.linear_models import fit_cluster, write_model
    from cgstore.btfstore.sparse.sources import scan_materials
    from cgstore.btfstore.synthesis.database import Database
    from cgstore.formats.progress import progress_bar

    database = scan_materials(db, cluster=cluster, unlabelled=unlabelled)
    members = database.cluster(cluster)
    if holdout:
        members = list(Database(members).split(holdout)[0].entries)
    out = out or f"{cluster.replace(' ', '_')}_p{patch}_basis.h5"
    ranks = parse_ranks(material_ranks)
    total = len(members) * 3
    with progress_bar(total, f"fit {cluster}", enabled=True, unit="fit") as bar:
        with connect(scheduler) as runner:
            model = fit_cluster(
                members,
                patch_size=patch,
                fit_stride=fit_stride,
                rank=rank,
                material_ranks=ranks,
                color_model=None if color_model == "rgb" else color_model,
                cluster=cluster,
                rows_per_block=rows_per_block,
                scheduler=runner,
                progress=lambda event: bar.update(event.advance),
            )
    groups = write_model(out, model, overwrite=force)
    info = {
        "output": out,
        "groups": groups,
        "cluster": cluster,
        "patch_size": patch,
        "fit_stride": model.fit_stride,
        "ranks": model.ranks,
        "training_materials": model.training,
        "seconds": model.fit_seconds,
    }
    if as_json:
        _echo_json(info)
        return
    click.echo(f"wrote {out}: {', '.join(groups)}")
    click.echo(f"cluster {cluster}, p = {patch}, ranks {model.ranks}, {len(members)} materials")


@click.command("merge-basis")
@click.argument(
    "bases",
    metavar="BASIS...",
    nargs=-1,
    required=True,
    type=click.Path(exists=True, dir_okay=False),
)
@click.option("-o", "--out", required=True, help="Store for the global basis.")
@click.option(
    "--rank", default=2048, show_default=True, help="Basis vectors per channel (paper: 2048)."
)
@click.option(
    "--name",
    default="global",
    show_default=True,
    help="Name of the merged model (its groups: btf_basis/NAME/<channel>).",
)
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def merge_basis(
    bases: tuple[str, ...], out: str, rank: int, name: str, force: bool, as_json: bool
) -> None:
    """Merge the cluster bases stored in BASIS... into one global basis (den Brok et al. 4.1.1:
    per-material eigenspaces merged per cluster, then globally), for materials of no known
    cluster. Every basis of every store is merged; they must share the direction sampling,
    patch size and colour model."""
    from cgstore.btfstore.sparse.global_model import global_model, stored_cluster_models
    from cgstore.btfstore.sparse.linear_models import write_model

    models = stored_cluster_models(bases)
    merged = global_model(models, rank, cluster=name)
    groups = write_model(out, merged, overwrite=force)
    info = {
        "output": out,
        "groups": groups,
        "clusters": [m.cluster for m in models],
        "patch_size": merged.patch_size,
        "ranks": merged.ranks,
        "training_materials": merged.training,
    }
    if as_json:
        _echo_json(info)
        return
    click.echo(f"wrote {out}: {', '.join(groups)}")
    click.echo(
        f"global model of {len(models)} clusters ({', '.join(info['clusters'])}), "
        f"p = {merged.patch_size}, ranks {merged.ranks}, {len(merged.training)} materials"
    )


@click.command("plan")
@click.argument("basis", type=click.Path(exists=True, dir_okay=False))
@click.option("--samples", default=1369, show_default=True, help="Direction pairs to measure.")
@click.option(
    "--device",
    type=click.Choice(["free", "dome", "pmap7"]),
    default="free",
    show_default=True,
    help="free: any pair; dome: whole acquisition units (see --unit); pmap7: the paper's baseline.",
)
@click.option(
    "--unit",
    type=click.Choice(["light", "view"]),
    default="light",
    show_default=True,
    help="dome: what one shot records. light: one flash seen by every camera (the parallel "
    "camera dome of den Brok et al., Dome I); view: one camera under every flash.",
)
@click.option(
    "--condition",
    default=None,
    metavar="CHANNEL|max",
    help="What Algorithm 1 minimises: kappa(M U) of one channel's basis (default the first, "
    "logY, as the paper's Algorithm 1 tests one basis), or max: the largest kappa over all "
    "channels (the joint system one plan measures). kappa is reported for every channel.",
)
@click.option("--group", default=None, help="Basis group prefix (default: the only one).")
@click.option("--rank", default=None, type=int, help="Use the first RANK basis vectors.")
@click.option("--steps", default=2000, show_default=True, help="Step budget of Algorithm 1.")
@click.option("--seed", default=0, show_default=True, help="Random seed.")
@click.option("-o", "--out", default=None, help="Store for the planned basis (default: BASIS).")
@click.option("--export-angles", default=None, help="Also write the plan as CSV of angles [deg].")
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def plan(
    basis: str,
    samples: int,
    device: str,
    unit: str,
    condition: str | None,
    group: str | None,
    rank: int | None,
    steps: int,
    seed: int,
    out: str | None,
    export_angles: str | None,
    force: bool,
    as_json: bool,
) -> None:
    """Choose the measured (light, view) pairs for BASIS (Algorithm 1 or the pmap7 baseline)."""
    from cgstore.btfstore.sparse.linear_models import read_model, write_model
    from cgstore.btfstore.sparse.sampling_plans import plan_for_model
    from cgstore.formats.errors import CgstoreError
    from cgstore.formats.progress import progress_bar

    model = read_model(basis, group)
    if device != "dome" and unit != "light":
        raise CgstoreError(f"--unit {unit} applies to --device dome, not {device}")
    if rank is not None:
        if out is None:
            raise CgstoreError("--rank truncates the basis: give --out for the planned copy")
        model = model.truncated(rank)
    with progress_bar(steps, "plan", enabled=device != "pmap7", unit="step") as bar:
        made = plan_for_model(
            model,
            samples,
            device=device,
            condition=condition,
            steps=steps,
            seed=seed,
            progress=lambda event: bar.update(event.advance),
            **({"unit": unit} if device == "dome" else {}),
        )
    model.plan = made
    target = out or basis
    prefix = group or None
    if prefix is None:
        from cgstore.btfstore.sparse.linear_models import model_groups

        prefix = next(iter(model_groups(basis)))
    write_model(target, model, prefix=prefix, overwrite=force or target == basis)
    if export_angles:
        made.export_angles(export_angles, model, overwrite=force)
    info = {
        "output": target,
        "device": made.device,
        "unit": made.unit or None,
        "condition": made.condition or None,
        "samples": made.n_samples,
        "shots": made.shots,
        "kappa": dict(zip(model.channels, made.kappa, strict=True)),
        "kappa_max": max(made.kappa),
        "report": made.report.to_dict() if made.report else None,
    }
    if as_json:
        _echo_json(info)
        return
    unit_text = f", one {made.unit} a shot" if made.unit else ""
    click.echo(
        f"wrote plan ({made.device}{unit_text}, {made.n_samples} samples, {made.shots} shots) "
        f"to {target}"
    )
    for name, kappa in info["kappa"].items():
        mark = " (minimised)" if made.condition in (name, "max") else ""
        click.echo(f"  kappa(M U) {name}: {kappa:.4g}{mark}")
    if made.report is not None:
        r = made.report
        click.echo(
            f"  {r.steps}/{r.budget} steps, {r.accepted} accepted, kappa {r.initial_kappa:.4g} -> "
            f"{r.final_kappa:.4g}, {'converged' if r.converged else 'step budget reached'}"
        )


@click.command("reconstruct")
@click.argument("basis", type=click.Path(exists=True, dir_okay=False))
@click.argument("plan_store", metavar="PLAN", type=click.Path(exists=True, dir_okay=False))
@click.argument("measurement", type=click.Path(exists=True, dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--group", default=None, help="Basis group prefix in BASIS.")
@click.option("--plan-group", default=None, help="Planned basis group prefix in PLAN.")
@click.option("--measurement-group", default=None, help="btf group of MEASUREMENT.")
@click.option("--out-group", default=None, help="Group in OUT.")
@click.option(
    "--output",
    type=click.Choice(["btf", "btf_factors"]),
    default="btf",
    show_default=True,
)
@click.option("--coded", is_flag=True, help="btf output: keep the range-reduced channels.")
@click.option("--rank", default=None, type=int, help="Use the first RANK basis vectors.")
@click.option("--rcond", default=1e-10, show_default=True, help="Relative singular value cut-off.")
@click.option("--max-kappa", default=1e8, show_default=True, help="Refuse plans above this kappa.")
@click.option("--float32", "use_float32", is_flag=True, help="float32 block products.")
@click.option("--rows-per-block", default=None, type=int, help="Texel rows per block.")
@click.option("--scheduler", default=None, help="Dask scheduler address (default in-process).")
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def reconstruct(
    basis: str,
    plan_store: str,
    measurement: str,
    out: str,
    group: str | None,
    plan_group: str | None,
    measurement_group: str | None,
    out_group: str | None,
    output: str,
    coded: bool,
    rank: int | None,
    rcond: float,
    max_kappa: float,
    use_float32: bool,
    rows_per_block: int | None,
    scheduler: str | None,
    force: bool,
    as_json: bool,
) -> None:
    """Reconstruct the full BTF from MEASUREMENT (images at PLAN's directions) into OUT.

    MEASUREMENT is a btf or btf_factors store (e.g. a converted Bonn DFMF file); only the
    plan's directions are read or decoded, block by block."""
    import numpy as np
    from cgstore.btfstore.factorize.distributed import connect
    from cgstore.btfstore.sparse.linear_models import read_model
    from cgstore.btfstore.sparse.reconstruct import reconstruct as run
    from cgstore.btfstore.sparse.reconstruct import stored_measurement
    from cgstore.formats.errors import ParameterError
    from cgstore.formats.progress import progress_bar

    model = read_model(basis, group)
    planned = read_model(plan_store, plan_group)
    if planned.plan is None:
        raise ParameterError(
            f"{plan_store}: holds no sampling plan; make one with `cgstore btf plan`"
        )
    if (planned.n_light, planned.n_view) != (model.n_light, model.n_view):
        raise ParameterError(
            f"{plan_store}: plan is for {planned.n_light} x {planned.n_view} directions, the "
            f"basis has {model.n_light} x {model.n_view}"
        )
    meas = stored_measurement(measurement, measurement_group, model, planned.plan)
    with progress_bar(meas.shape[0], "reconstruct", enabled=True, unit="row") as bar:
        with connect(scheduler) as runner:
            report = run(
                model,
                meas,
                out,
                out_group,
                plan=planned.plan,
                output=output,
                decode=not coded,
                rank=rank,
                rcond=rcond,
                max_kappa=max_kappa,
                dtype=np.float32 if use_float32 else np.float64,
                rows_per_block=rows_per_block,
                scheduler=runner,
                overwrite=force,
                progress=lambda event: bar.update(event.advance),
            )
    if as_json:
        _echo_json(report.to_dict())
        return
    click.echo(f"wrote {report.output}:{report.group} from {report.samples} samples")
    for name, k, r, res in zip(
        report.channels, report.kappa, report.rank, report.residual, strict=True
    ):
        click.echo(f"  {name}: kappa {k:.4g}, rank {r}, relative residual {res:.4e}")


#: The commands to attach to the ``btf`` group.
commands = [fit_basis, merge_basis, plan, reconstruct]

"""Out-of-core analytics of stored runs: passes over frame windows, never all frames at once.

Per frame: melted fraction of the initial ice mass, remaining ice mass, the
mass-weighted mean temperature of each phase, the surge-front position
(largest coordinate of a water particle along an axis) and the kinetic
energy. Each block of frames is read with :func:`formats.blocks.iter_blocks`
(chunk aligned, bounded by ``max_bytes``); only the per-frame numbers stay in
memory. :func:`stats_many` maps the same function over many stores on Dask
(workers reopen each file by path).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats import blocks, storage, store
from cgstore.formats.errors import StoreError, where
from cgstore.formats.schemas.particles import PHASES

if TYPE_CHECKING:
    import xarray as xr

_VARS = ("phase", "temperature", "velocity", "position")


def run_stats(
    path: str | os.PathLike,
    group: str | None = None,
    *,
    axis: int = 0,
    max_bytes: int = 16 * 2**20,
) -> xr.Dataset:
    """Per-frame statistics of a stored run as an :class:`xarray.Dataset` (dim ``frame``).

    Variables: ``time`` (s), ``melt_fraction`` (1), ``ice_mass`` (kg),
    ``mean_temperature`` (frame, phase) in degC (NaN where a phase is absent),
    ``front_position`` (m, NaN without water), ``kinetic_energy`` (J).

    Examples
    --------
    >>> import tempfile, os
    >>> from cgstore.sims.sph.scenes import dam_break
    >>> from cgstore.sims.sph.run import run_scene
    >>> p = os.path.join(tempfile.mkdtemp(), "db.h5")
    >>> sc = dam_break(resolution=4); sc["output"] = {"steps": 2, "frame_every": 1}
    >>> _ = run_scene(sc, p)
    >>> run_stats(p).sizes["frame"]
    3
    """
    import xarray as xr

    path = Path(path)
    group = store.resolve_group(path, group)
    with storage.open_store(path) as f:  # HDF5 or Zarr
        g = f[group]
        for v in _VARS + ("mass", "time"):
            if v not in g:
                raise StoreError(f"{where(path, group, v)}: missing, not a particles run")
        mass = g["mass"][...].astype(np.float64)
        time = g["time"][...]
        phase0 = g["phase"][0] if g["phase"].shape[0] else np.zeros(0, np.int8)
        has_melt = "melt_fraction" in g
        n = mass.shape[0]
    nf = len(time)
    length = max(1, int(max_bytes // max(1, n * 3 * 4 * 3)))
    ice0 = phase0 == PHASES["ice"]
    ice_mass0 = float(mass[ice0].sum())
    codes = list(PHASES.values())
    melt = np.full(nf, np.nan)
    ice_mass = np.zeros(nf)
    mean_t = np.full((nf, len(codes)), np.nan)
    front = np.full(nf, np.nan)
    kin = np.zeros(nf)
    names = list(_VARS) + (["melt_fraction"] if has_melt else [])
    iters = [blocks.iter_blocks(path, group, v, "frame", length=length) for v in names]
    for parts in zip(*iters, strict=True):
        b0 = parts[0]
        data = {name: p.data for name, p in zip(names, parts, strict=True)}
        for k in range(b0.stop - b0.start):
            i = b0.start + k
            ph = data["phase"][k]
            t = data["temperature"][k].astype(np.float64)
            v = data["velocity"][k].astype(np.float64)
            x = data["position"][k]
            kin[i] = 0.5 * float(np.sum(mass * np.sum(v * v, axis=1)))
            for c_i, code in enumerate(codes):
                m = ph == code
                if m.any():
                    mean_t[i, c_i] = float(np.sum(mass[m] * t[m]) / np.sum(mass[m]))
            water = ph == PHASES["water"]
            if water.any():
                front[i] = float(x[water, axis].max())
            if has_melt:
                mf = data["melt_fraction"][k].astype(np.float64)
                icew = (ph == PHASES["ice"]) | (ph == PHASES["water"])
                ice_mass[i] = float(np.sum(mass[icew] * (1.0 - mf[icew])))
                if ice_mass0 > 0:
                    melt[i] = float(np.sum(mass[ice0] * mf[ice0]) / ice_mass0)
            else:
                ice_mass[i] = float(mass[ph == PHASES["ice"]].sum())
                if ice_mass0 > 0:
                    melt[i] = 1.0 - ice_mass[i] / ice_mass0
    return xr.Dataset(
        {
            "melt_fraction": ("frame", melt, {"units": "1"}),
            "ice_mass": ("frame", ice_mass, {"units": "kg"}),
            "mean_temperature": (("frame", "phase"), mean_t, {"units": "degC"}),
            "front_position": ("frame", front, {"units": "m"}),
            "kinetic_energy": ("frame", kin, {"units": "J"}),
        },
        coords={"time": ("frame", time, {"units": "s"}), "phase": list(PHASES)},
        attrs={"store": str(path), "group": group},
    )


def stats_panels(stats: Any) -> list[tuple[str, list[tuple[str, np.ndarray]]]]:
    """The panels :func:`plot_stats` draws: ``(y label, [(curve name, values)])``, only what
    the run has (no melt panel without ice, no surge front without water)."""
    temps = [
        (str(name), stats["mean_temperature"].values[:, i])
        for i, name in enumerate(stats["phase"].values)
        if np.isfinite(stats["mean_temperature"].values[:, i]).any()
    ]
    panels: list[tuple[str, list[tuple[str, np.ndarray]]]] = []
    if np.isfinite(stats["melt_fraction"].values).any():
        panels.append(("melted fraction of ice", [("", stats["melt_fraction"].values)]))
    if temps:
        panels.append(("mean temperature (degC)", temps))
    if np.isfinite(stats["front_position"].values).any():
        panels.append(("surge front (m)", [("", stats["front_position"].values)]))
    panels.append(("kinetic energy (J)", [("", stats["kinetic_energy"].values)]))
    return panels


def plot_stats(stats: Any, out: str | os.PathLike) -> Path:
    """A PNG of what the run has, against time: melt fraction (runs with ice), mean
    temperatures, surge front (runs with water) and kinetic energy, one panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cgstore.formats.store import atomic_file

    t = stats["time"].values
    panels = stats_panels(stats)
    cols = 1 if len(panels) == 1 else 2
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3 * rows), constrained_layout=True)
    axes = np.atleast_1d(axes).ravel()
    for ax, (label, curves) in zip(axes, panels, strict=False):
        for name, y in curves:
            ax.plot(t, y, label=name or None)
        ax.set(xlabel="t (s)", ylabel=label)
        if len(curves) > 1 or curves[0][0]:
            ax.legend()
    for ax in axes[len(panels) :]:
        ax.remove()
    out = Path(out)
    with atomic_file(out, overwrite=True) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return out


def stats_many(
    paths: Sequence[str | os.PathLike], *, scheduler: Any = None, group: str | None = None
) -> list[Any]:
    """:func:`run_stats` of many stores as Dask tasks (``scheduler``: a Client or address).

    Each task opens its own file by path; only the small per-frame tables travel back.
    """
    import dask

    tasks = [dask.delayed(run_stats)(str(p), group) for p in paths]
    if scheduler is None:
        return list(dask.compute(*tasks, scheduler="threads"))
    if isinstance(scheduler, str):
        from distributed import Client

        with Client(scheduler) as client:
            return list(client.compute(tasks, sync=True))
    return list(scheduler.compute(tasks, sync=True))

"""Runs streamed into a ``particles`` dataset, resumable from the last frame.

Layout of the dataset group (default ``particles/<scene name>``):

- the ``particles`` schema variables, one frame appended every
  ``output.frame_every`` steps (float32 state, as the schema declares), plus
  ``melt_fraction(frame, particle)`` (0..1 for ice/water, 0 for air/walls);
- the full-precision state of the last stored frame in two checkpoint slots
  (``checkpoint_{a,b}_{position,velocity,enthalpy,phase,body}``, float64/int):
  a frame is appended first, then the *other* slot is written, then the
  ``checkpoint`` attribute (JSON: slot, frame, step, time, rigid body
  velocities) is switched to it. A kill at any point leaves the previous
  slot and its attribute intact, so :func:`resume_run` restarts from the last
  complete checkpoint (dropping a frame appended after it) and repeats the
  uninterrupted run bit for bit;
- the normalised scene (``scene`` attribute, JSON) so the run can be rebuilt.

Concurrent readers, two ways (both tested with a reader process against a
writer process):

- default: the writer holds the file open only while it appends one frame
  (open, append, flush, close), so readers can open the store between
  frames; :func:`open_when_free` retries while the writer holds the HDF5
  file lock, and the writer retries while a reader holds it. The file keeps
  HDF5's earliest format, so every netCDF-4 reader (HDF5 1.8 included) reads it;
- ``swmr=True``: real HDF5 SWMR (:mod:`cgstore.formats.swmr`, with the run's
  checkpoint record in :mod:`cgstore.sims.sph.swmr`): the store is created
  with the HDF5 1.10 format bounds SWMR needs (``libver=("v110", "v110")``),
  the writer stays open in SWMR mode and readers use
  :func:`cgstore.sims.sph.swmr.open_swmr` at any time. Readers need HDF5 >=
  1.10 (``h5dump``/``ncdump`` of HDF5 1.10, current netCDF4-python, h5netcdf
  and h5py wheels all qualify).
"""

from __future__ import annotations

import json
import os
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats import store
from cgstore.formats.errors import StoreError, where
from cgstore.formats.schemas import particles as particles_schema

from . import swmr as _swmr
from .phase import melt_fraction
from .scenes import build_scene, validate_scene
from .solver import Solver

if TYPE_CHECKING:
    import xarray as xr

_SLOT_VARS = ("position", "velocity", "enthalpy", "phase", "body", "acceleration")


@dataclass
class RunResult:
    """What a run did: store path, group, frames stored, steps and simulated time."""

    path: Path
    group: str
    frames: int
    steps: int
    time_s: float


def _frame_arrays(solver: Solver) -> dict[str, np.ndarray]:
    s = solver.state
    mf = melt_fraction(s.e, s.phase, solver.mat)
    mf = np.where(np.isnan(mf), 0.0, mf)
    return {
        "time": np.array([solver.time]),
        "position": s.x[None].astype(np.float32),
        "velocity": s.v[None].astype(np.float32),
        "temperature": s.temperature[None].astype(np.float32),
        "density": s.rho[None].astype(np.float32),
        "phase": s.phase[None].astype(np.int8),
        "melt_fraction": mf[None].astype(np.float32),
    }


def _slot_arrays(solver: Solver) -> dict[str, np.ndarray]:
    s = solver.state
    return {
        "position": s.x.copy(),
        "velocity": s.v.copy(),
        "enthalpy": s.e.copy(),
        "phase": s.phase.astype(np.int8),
        "body": s.body.astype(np.int32),
        # the last accelerations decide who sleeps in the next step
        "acceleration": solver.accel.copy(),
    }


_SLOT_DIMS = {
    "position": ("particle", "space"),
    "velocity": ("particle", "space"),
    "enthalpy": ("particle",),
    "phase": ("particle",),
    "body": ("particle",),
    "acceleration": ("particle", "space"),
}


def _checkpoint_record(solver: Solver, slot: str, frame: int) -> dict[str, Any]:
    return {
        "slot": slot,
        "frame": int(frame),
        "step": int(solver.step_count),
        "time": float(solver.time),
        "body_state": solver.body_state.tolist(),
        "accel_valid": bool(solver.accel_valid),
    }


def _checkpoint_attr(solver: Solver, slot: str, frame: int) -> str:
    return json.dumps(_checkpoint_record(solver, slot, frame))


def _initial_dataset(solver: Solver, scene: dict[str, Any]) -> xr.Dataset:
    s = solver.state
    f = _frame_arrays(solver)
    mat = solver.mat
    ds = particles_schema.from_numpy(
        f["time"],
        f["position"],
        f["velocity"],
        f["temperature"],
        f["density"],
        f["phase"],
        s.mass,
        solver.rest_density().astype(np.float32),
        mat.viscosity[s.phase].astype(np.float32),
        s.body0,
        kernel="cubic_spline",
        smoothing_radius_force_m=solver.cfg.h_force,
        smoothing_radius_heat_m=solver.cfg.h_heat,
        time_step_s=float(solver.time_step()) if s.n else 0.0,
        gravity_m_s2=np.asarray(solver.cfg.gravity, float),
        scene=scene,
        materials=json.dumps(mat.to_dict()),
        checkpoint=_checkpoint_attr(solver, "a", 0),
        frame_every_steps=int(scene["output"]["frame_every"]),
        particle_spacing_m=float(scene["spacing"]),
    )
    ds["melt_fraction"] = (("frame", "particle"), f["melt_fraction"], {"units": "1"})
    slot = _slot_arrays(solver)
    for tag in ("a", "b"):
        for name in _SLOT_VARS:
            ds[f"checkpoint_{tag}_{name}"] = (_SLOT_DIMS[name], slot[name])
    return ds


def _write_checkpoint(path: Path, group: str, solver: Solver, frame: int) -> None:
    with store.open_h5(path, "a") as f:
        g = f[group]
        current = json.loads(g.attrs["checkpoint"])
        slot = "b" if current["slot"] == "a" else "a"
        for name, arr in _slot_arrays(solver).items():
            g[f"checkpoint_{slot}_{name}"][...] = arr
        f.flush()
        g.attrs["checkpoint"] = _checkpoint_attr(solver, slot, frame)
        f.flush()


class _LockedAppender:
    """Default writer: open, append one frame (or checkpoint), close; retry on the lock."""

    def __init__(self, path: Path, group: str) -> None:
        self.path, self.group = path, group

    def append(self, arrays: dict[str, np.ndarray]) -> None:
        def append_frame() -> None:
            with store.append(self.path) as st:
                st.append(self.group, "frame", arrays)

        _swmr.when_unlocked(append_frame)

    def checkpoint(self, solver: Solver, frame: int) -> None:
        _swmr.when_unlocked(lambda: _write_checkpoint(self.path, self.group, solver, frame))

    def close(self) -> None:
        pass


class _SwmrAppender(_swmr.SwmrAppender):
    def checkpoint(self, solver: Solver, frame: int) -> None:
        slot = "b" if self.current()["slot"] == "a" else "a"
        self.write_checkpoint(_slot_arrays(solver), _checkpoint_record(solver, slot, frame))


def _end_reached(solver: Solver, out: dict[str, Any]) -> bool:
    if solver.step_count >= int(out["steps"]):
        return True
    return out["t_end"] is not None and solver.time >= float(out["t_end"])


def _advance(
    path: Path,
    group: str,
    solver: Solver,
    scene: dict[str, Any],
    frames: int,
    *,
    progress: bool,
    max_frames: int | None,
    on_frame: Callable[[int, Solver], None] | None,
    swmr: bool = False,
) -> RunResult:
    from cgstore.formats.progress import progress_bar

    out = scene["output"]
    every = max(1, int(out["frame_every"]))
    total = int(out["steps"])
    writer = _SwmrAppender(path, group) if swmr else _LockedAppender(path, group)
    try:
        with progress_bar(total, f"sim {scene['name']}", enabled=progress, unit="step") as bar:
            bar.update(solver.step_count)
            while not _end_reached(solver, out):
                if max_frames is not None and frames >= max_frames:
                    break
                solver.step()
                bar.update(1)
                if solver.step_count % every == 0 or _end_reached(solver, out):
                    solver.refresh()
                    writer.append(_frame_arrays(solver))
                    writer.checkpoint(solver, frames)
                    frames += 1
                    if on_frame is not None:
                        on_frame(frames, solver)
    finally:
        writer.close()
    return RunResult(path, group, frames, solver.step_count, solver.time)


def run_scene(
    scene: dict[str, Any],
    path: str | os.PathLike,
    *,
    group: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    max_frames: int | None = None,
    on_frame: Callable[[int, Solver], None] | None = None,
    swmr: bool = False,
    memory_budget_bytes: float | None = None,
) -> RunResult:
    """Simulate ``scene`` and stream its frames into a new store ``path``.

    Parameters
    ----------
    scene
        Scene mapping (validated here, see :mod:`sims.sph.scenes`).
    path
        Store file to create.
    group
        Dataset group; default ``particles/<scene name>``.
    overwrite
        Replace ``group`` if the store holds it (other groups are kept; with
        ``swmr`` a store in the default format holding other groups is refused,
        see :func:`cgstore.formats.swmr.write_dataset`).
    progress
        Progress bar on stderr (terminals only).
    max_frames
        Stop after this many stored frames (the run stays resumable).
    on_frame
        Called with (frames stored, solver) after each appended frame.
    swmr
        Write in HDF5 SWMR mode (latest file format; :mod:`sims.sph.swmr`).
    memory_budget_bytes
        Refuse a scene estimated to need more memory [bytes] (default 8 GiB).

    Examples
    --------
    >>> import tempfile, os
    >>> from cgstore.sims.sph.scenes import dam_break
    >>> sc = dam_break(resolution=4)
    >>> sc["output"] = {"steps": 4, "frame_every": 2}
    >>> r = run_scene(sc, os.path.join(tempfile.mkdtemp(), "db.h5"))
    >>> r.frames, r.steps
    (3, 4)
    """
    scene = validate_scene(scene)
    built = build_scene(scene, memory_budget_bytes=memory_budget_bytes)
    solver = Solver(built.state, built.materials, built.settings)
    path = Path(path)
    group = "/" + (group or f"particles/{scene['name']}").strip("/")
    ds = _initial_dataset(solver, built.scene)
    if swmr:
        _swmr.create_store(path, group, ds, overwrite=overwrite)
    else:
        store.write_dataset(path, group, ds, if_exists="replace_group" if overwrite else "fail")
    return _advance(
        path,
        group,
        solver,
        built.scene,
        1,
        progress=progress,
        max_frames=max_frames,
        on_frame=on_frame,
        swmr=swmr,
    )


def _truncate_frames(path: Path, group: str, n: int) -> None:
    """Drop the frames written after the checkpoint ``n`` frames in (a killed run's tail)."""
    with store.open_h5(path) as f:
        stored = int(f[group]["time"].shape[0])
    if stored > n:
        with store.append(path) as st:
            st.truncate(group, "frame", n)


def load_checkpoint(
    path: str | os.PathLike,
    group: str | None = None,
    *,
    memory_budget_bytes: float | None = None,
) -> tuple[Solver, dict, int]:
    """Rebuild the solver at the last complete checkpoint of a stored run.

    Returns the solver, the scene and the number of frames up to that checkpoint.
    ``memory_budget_bytes`` bounds the scene's estimated memory as in :func:`run_scene`.
    """
    path = Path(path)
    group = store.resolve_group(path, group)
    with store.open_h5(path) as f:
        g = f[group]
        try:
            scene = json.loads(g.attrs["scene"])
            ck = _swmr.read_checkpoint(g)
        except (KeyError, ValueError):
            raise StoreError(
                f"{where(path, group)}: not a resumable run (no scene/checkpoint attributes)"
            ) from None
        slot = {
            name: g[f"checkpoint_{ck['slot']}_{name}"][...]
            for name in _SLOT_VARS
            if f"checkpoint_{ck['slot']}_{name}" in g  # older runs lack accelerations
        }
    built = build_scene(scene, memory_budget_bytes=memory_budget_bytes)
    st = built.state
    if slot["position"].shape != st.x.shape:
        raise StoreError(
            f"{where(path, group)}: checkpoint has {slot['position'].shape[0]} particles, "
            f"the scene builds {st.n}"
        )
    st.x[...] = slot["position"]
    st.v[...] = slot["velocity"]
    st.e[...] = slot["enthalpy"]
    st.phase[...] = slot["phase"]
    st.body[...] = slot["body"]
    solver = Solver(
        st,
        built.materials,
        built.settings,
        body_state=np.asarray(ck["body_state"], float).reshape(-1, 6),
        time=ck["time"],
        step_count=ck["step"],
        settle=False,
    )
    if "acceleration" in slot:
        solver.accel[...] = slot["acceleration"]
        solver.accel_valid = bool(ck.get("accel_valid", True))
    return solver, built.scene, int(ck["frame"]) + 1


def resume_run(
    path: str | os.PathLike,
    group: str | None = None,
    *,
    progress: bool = False,
    max_frames: int | None = None,
    steps: int | None = None,
    memory_budget_bytes: float | None = None,
) -> RunResult:
    """Continue a stored run from its last complete frame to the scene's end.

    ``steps`` raises the scene's total step count (to run further than planned);
    ``memory_budget_bytes`` bounds the scene's estimated memory (default 8 GiB).
    """
    path = Path(path)
    # a killed SWMR writer leaves its "open for write" flags (no-op on other files)
    _swmr.clear_status_flags(path)
    group = store.resolve_group(path, group)
    swmr = _swmr.is_swmr_run(path, group)
    solver, scene, frames = load_checkpoint(path, group, memory_budget_bytes=memory_budget_bytes)
    if steps is not None:
        scene["output"]["steps"] = int(steps)
        with store.open_h5(path, "a") as f:
            f[group].attrs["scene"] = json.dumps(scene)
    _truncate_frames(path, group, frames)
    return _advance(
        path,
        group,
        solver,
        scene,
        frames,
        progress=progress,
        max_frames=max_frames,
        on_frame=None,
        swmr=swmr,
    )


def open_when_free(
    path: str | os.PathLike, group: str | None = None, *, timeout_s: float = 10.0
) -> xr.Dataset:
    """Open a store that a simulation may be appending to, retrying while it is locked.

    Returns an in-memory (loaded) :class:`xarray.Dataset` of the frames stored so far.
    """
    deadline = _time.monotonic() + timeout_s
    while True:
        try:
            with store.open_dataset(path, group) as ds:
                return ds.load()
        except (StoreError, OSError, KeyError):
            if _time.monotonic() > deadline:
                raise
            _time.sleep(0.02)


__all__ = ["RunResult", "run_scene", "resume_run", "load_checkpoint", "open_when_free"]

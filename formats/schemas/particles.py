"""Schema ``particles``: SPH particle trajectories, appended frame by frame.

Per-frame state is stored for every particle (inactive ones keep their last
values); ``frame`` is unlimited so a running simulation appends to it.
Chunks hold a few frames x a block of particles, so one frame, one particle's
history or one time window are each cheap to read.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ._build import build_dataset
from ._spec import Attr, Dim, Schema, Var

if TYPE_CHECKING:
    import xarray as xr

#: Flag table of the ``phase`` variable (CF ``flag_values``/``flag_meanings``).
PHASES = {"ice": 0, "water": 1, "air": 2, "solid": 3}
#: Phases whose particles make up the free surface an export builds (``--surfaces``).
SURFACE_PHASES = ("ice", "water")

SCHEMA = Schema(
    kind="particles",
    version=1,
    description="Particle trajectories of an SPH simulation with per-frame state.",
    dims=(
        Dim("frame", unlimited=True, description="stored output frame"),
        Dim("particle", description="particle"),
        Dim("space", size=3, description="x, y, z (z up)"),
    ),
    variables=(
        Var(
            "time",
            ("frame",),
            dtypes=("float64",),
            units="s",
            coord=True,
            description="simulated time of the frame",
        ),
        Var("position", ("frame", "particle", "space"), units="m", description="position"),
        Var("velocity", ("frame", "particle", "space"), units="m s-1", description="velocity"),
        Var("temperature", ("frame", "particle"), units="degC", description="temperature"),
        Var("density", ("frame", "particle"), units="kg m-3", description="SPH density"),
        Var(
            "phase",
            ("frame", "particle"),
            dtypes=("int8",),
            description="phase flag (see flag_meanings)",
        ),
        Var("mass", ("particle",), units="kg", description="particle mass"),
        Var("rest_density", ("particle",), units="kg m-3", description="rest density"),
        Var("viscosity", ("particle",), units="Pa s", description="dynamic viscosity"),
        Var(
            "body_id",
            ("particle",),
            dtypes=("int32",),
            description="rigid body the particle belongs to, -1 for fluid/air",
        ),
    ),
    attrs=(
        Attr("kernel", description="SPH kernel name, e.g. 'cubic_spline'"),
        Attr("smoothing_radius_force_m", "float", units="m", description="h_F"),
        Attr("smoothing_radius_heat_m", "float", units="m", description="h_H"),
        Attr("time_step_s", "float", units="s", description="(initial) solver time step"),
        Attr("gravity_m_s2", "floats", units="m s-2", description="gravity vector"),
        Attr("scene", "json", description="full scene description to reproduce or resume"),
        Attr(
            "particle_spacing_m",
            "float",
            required=False,
            units="m",
            description="initial particle spacing; exported surfaces are built at this scale "
            "(default: half smoothing_radius_force_m)",
        ),
    ),
    chunks={"frame": 4, "particle": 16384},
    extra_variables=True,
)


def from_numpy(
    time: Any,
    position: Any,
    velocity: Any,
    temperature: Any,
    density: Any,
    phase: Any,
    mass: Any,
    rest_density: Any,
    viscosity: Any,
    body_id: Any = None,
    *,
    kernel: str = "cubic_spline",
    smoothing_radius_force_m: float,
    smoothing_radius_heat_m: float,
    time_step_s: float,
    gravity_m_s2: Any = (0.0, 0.0, -9.81),
    scene: dict[str, Any] | None = None,
    **attrs: Any,
) -> xr.Dataset:
    """Build a validated ``particles`` dataset.

    Parameters
    ----------
    time
        (frame,) seconds.
    position, velocity
        (frame, particle, 3) in m and m/s.
    temperature, density, phase
        (frame, particle) in degC, kg/m^3 and :data:`PHASES` codes.
    mass, rest_density, viscosity, body_id
        (particle,) static properties; ``body_id`` defaults to -1 (no body).

    Examples
    --------
    >>> import numpy as np
    >>> n = 4
    >>> ds = from_numpy([0.0], np.zeros((1, n, 3)), np.zeros((1, n, 3)), np.zeros((1, n)),
    ...                 np.full((1, n), 1000.0), np.ones((1, n), np.int8), np.ones(n),
    ...                 np.full(n, 1000.0), np.full(n, 1e-3), smoothing_radius_force_m=0.1,
    ...                 smoothing_radius_heat_m=0.1, time_step_s=1e-3)
    >>> ds.phase.attrs["flag_meanings"]
    'ice water air solid'
    """
    n = np.shape(mass)[0]
    if body_id is None:
        body_id = np.full(n, -1, dtype=np.int32)
    ds = build_dataset(
        SCHEMA,
        {
            "time": np.asarray(time, dtype=np.float64),
            "position": position,
            "velocity": velocity,
            "temperature": temperature,
            "density": density,
            "phase": phase,
            "mass": mass,
            "rest_density": rest_density,
            "viscosity": viscosity,
            "body_id": np.asarray(body_id, dtype=np.int32),
        },
        {
            "kernel": kernel,
            "smoothing_radius_force_m": float(smoothing_radius_force_m),
            "smoothing_radius_heat_m": float(smoothing_radius_heat_m),
            "time_step_s": float(time_step_s),
            "gravity_m_s2": np.asarray(gravity_m_s2, dtype=np.float64),
            "scene": scene or {},
            **attrs,
        },
    )
    ds["phase"].attrs["flag_values"] = np.array(list(PHASES.values()), dtype=np.int8)
    ds["phase"].attrs["flag_meanings"] = " ".join(PHASES)
    return ds

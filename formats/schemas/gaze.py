"""Schema ``gaze``: one trial of head, eye and body motion, each stream on its own clock.

Every stream keeps the clock it was recorded with: a dimension ``time_<stream>``
(e.g. ``time_mocap`` at 120 Hz, ``time_eye`` at 60 Hz) with a coordinate of the
same name in seconds. Rates are never resampled silently. Missing samples are
NaN, never zeros. Angles are radians. Derived data (gait cycles, fitted model
parameters, model curves) sits beside the raw streams; variables beyond the
declared ones are allowed as long as their dimensions are declared.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ._build import build_dataset
from ._spec import STRING, Attr, Dim, Schema, Var

if TYPE_CHECKING:
    import xarray as xr

SCHEMA = Schema(
    kind="gaze",
    version=1,
    description="A motion-capture / eye-tracking trial with multi-rate streams.",
    dims=(
        Dim(
            r"time_[a-z0-9_]+",
            pattern=True,
            coord_units="s",
            description="clock of one stream, seconds from the trial start",
        ),
        Dim("marker", description="motion-capture marker (keypoint)"),
        Dim("space", size=3, description="x, y, z"),
        Dim(
            r"cycle(_[a-z]+)?",
            pattern=True,
            description="gait cycle: 'cycle', or e.g. 'cycle_step'/'cycle_stride' side by side",
        ),
        Dim("joint", description="skeleton joint"),
        Dim("rotation", size=3, description="rotation angles in the joint's channel order"),
        Dim("quaternion", size=4, description="orientation quaternion (w, x, y, z)"),
        Dim("analog", description="analog channel"),
        Dim("event", description="labelled event"),
        Dim("obstacle", description="obstacle on the path"),
        Dim("parameter", description="model parameter"),
        Dim("platform", description="force platform"),
        Dim("corner", size=4, description="corner of a force platform"),
    ),
    variables=(
        Var(
            "marker",
            ("marker",),
            dtypes=(STRING,),
            coord=True,
            required=False,
            description="marker label",
        ),
        Var(
            "marker_position",
            (r"time_mocap", "marker", "space"),
            required=False,
            units="m",
            description="marker trajectories, NaN where occluded",
        ),
        Var(
            "head_pitch",
            ("time_mocap",),
            required=False,
            units="rad",
            description="head pitch, positive looking down",
        ),
        Var(
            "eye_pitch",
            ("time_eye",),
            required=False,
            units="rad",
            description="eye-in-head pitch, positive looking down",
        ),
        Var(
            "cycle_start",
            ("cycle",),
            dtypes=("float64",),
            required=False,
            units="s",
            description="start time of the gait cycle",
        ),
        Var(
            "cycle_end",
            ("cycle",),
            dtypes=("float64",),
            required=False,
            units="s",
            description="end time of the gait cycle",
        ),
        Var(
            "obstacle_position",
            ("obstacle", "space"),
            dtypes=("float64", "float32"),
            required=False,
            units="m",
            description="obstacle positions",
        ),
    ),
    attrs=(
        Attr("trial", required=False, description="trial name"),
        Attr("source_file", required=False, description="file(s) the streams were read from"),
        Attr("device", required=False, description="recording devices"),
        Attr("reader", required=False, description="reader that produced the dataset"),
    ),
    chunks={r"time_[a-z0-9_]+": 4096},
    extra_variables=True,
)


def from_numpy(
    streams: dict[str, Any],
    variables: dict[str, Any] | None = None,
    **attrs: Any,
) -> xr.Dataset:
    """Build a validated ``gaze`` dataset from streams with their own clocks.

    Parameters
    ----------
    streams
        Stream name -> time stamps in seconds; creates ``time_<name>``.
    variables
        Declared variables by name (e.g. ``head_pitch``, ``marker``), or
        ``(dims, array[, attrs])`` tuples for undeclared ones.
    **attrs
        Dataset attributes (``trial``, ``source_file``, ``device``, ``reader``).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(5) / 120.0
    >>> ds = from_numpy({"mocap": t}, {"head_pitch": np.zeros(5)}, trial="demo")
    >>> ds.time_mocap.attrs["units"]
    's'
    """
    merged: dict[str, Any] = {}
    for name, stamps in streams.items():
        stamps = np.asarray(stamps, dtype=np.float64)
        if stamps.ndim != 1:
            from ..errors import SchemaError

            raise SchemaError(f"gaze: clock of stream {name!r} must be 1-D, got {stamps.shape}")
        dim = f"time_{name}"
        merged[dim] = ((dim,), stamps, {"units": "s", "long_name": f"clock of stream {name}"})
    merged.update(variables or {})
    return build_dataset(SCHEMA, merged, attrs)


def as_string_array(values: Any) -> np.ndarray:
    """Labels as a numpy string array (helper for readers)."""
    return np.asarray([str(v) for v in values], dtype=str)

"""Schema ``btf_basis``: a linear model (eigen-ABRDFs or eigen-ABTFs) for a material cluster.

``basis(row, component)`` has orthonormal columns; rows stack
(light, view, channel) for ABRDFs, or (light, view, channel, py, px) for
p x p ABTF patches (``patch_size`` = p, 1 for ABRDFs). An optional sampling
plan (``sample_row``) lists the measured rows and the condition number
kappa(M U) it reached.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ._build import build_dataset
from ._spec import STRING, Attr, Dim, Schema, Var
from .btf import COLOR_SPACES

if TYPE_CHECKING:
    import xarray as xr

SCHEMA = Schema(
    kind="btf_basis",
    version=1,
    description="Orthonormal basis of ABRDFs/ABTFs fitted to a cluster of materials.",
    dims=(
        Dim("row", description="basis row (light, view, channel[, patch texel])"),
        Dim("component", description="basis vector"),
        Dim("material", description="training material"),
        Dim("sample", description="measured row of a sampling plan"),
    ),
    variables=(
        Var(
            "basis",
            ("row", "component"),
            dtypes=("float32", "float64"),
            description="orthonormal basis vectors",
        ),
        Var(
            "singular_values",
            ("component",),
            dtypes=("float64", "float32"),
            description="singular value of each basis vector",
        ),
        Var(
            "mean",
            ("row",),
            dtypes=("float32", "float64"),
            required=False,
            description="mean ABRDF/ABTF of a centred model",
        ),
        Var(
            "training_material",
            ("material",),
            dtypes=(STRING,),
            coord=True,
            description="name of each training material",
        ),
        Var(
            "sample_row",
            ("sample",),
            dtypes=("int64", "int32"),
            required=False,
            description="rows measured by the sampling plan",
            indexes="row",
        ),
    ),
    attrs=(
        Attr("patch_size", "int", description="p of p x p ABTF patches; 1 for ABRDFs"),
        Attr("color_space", choices=COLOR_SPACES, description="space of the modelled values"),
        Attr("cluster", required=False, description="material class, e.g. 'leather'"),
        Attr(
            "condition_number",
            "float",
            required=False,
            description="kappa(M U) reached by the sampling plan",
        ),
        Attr("sampling", required=False, description="name of the direction sampling"),
    ),
)


def from_numpy(
    basis: Any,
    singular_values: Any,
    training_material: list[str] | tuple[str, ...],
    *,
    patch_size: int = 1,
    color_space: str = "yuv_log",
    mean: Any = None,
    sample_row: Any = None,
    **attrs: Any,
) -> xr.Dataset:
    """Build a validated ``btf_basis`` dataset.

    Examples
    --------
    >>> import numpy as np
    >>> q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(12, 3)))
    >>> ds = from_numpy(q, [3.0, 2.0, 1.0], ["leather01"])
    >>> ds.basis.shape
    (12, 3)
    """
    return build_dataset(
        SCHEMA,
        {
            "basis": basis,
            "singular_values": np.asarray(singular_values, dtype=np.float64),
            "mean": mean,
            "training_material": list(training_material),
            "sample_row": None if sample_row is None else np.asarray(sample_row, np.int64),
        },
        {"patch_size": int(patch_size), "color_space": color_space, **attrs},
    )

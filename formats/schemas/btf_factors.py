"""Schema ``btf_factors``: a BTF compressed as truncated SVDs per channel group.

For channel group ``g`` the BTF matrix block (rows stack (light, view,
channel-in-group), columns stack (y, x)) is ``U[g] @ diag(S[g]) @ V[g]``
using the first ``rank[g]`` components (the rest are zero padding, so groups
may have different ranks: e.g. 200 for log Y and 100 for U/Y and V/Y). One
group per channel is the Bonn DFMF layout; one group with every channel is
FMF. ``mean[g]`` (optional) is added back per row for centred models. The
range reduction is recorded in ``color_space``/``color_model`` so decoding is
exact.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..color_models import LINEAR_RGB_NAMES
from ._build import build_dataset
from ._directions import DIRECTION_DIMS, DIRECTION_VARS, direction_values
from ._spec import STRING, Attr, Dim, Schema, Var
from .btf import COLOR_SPACES

if TYPE_CHECKING:
    import xarray as xr

_FLOATS = ("float32", "float16", "float64")

SCHEMA = Schema(
    kind="btf_factors",
    version=1,
    description="A BTF stored as truncated SVD factors U, S, V per channel group.",
    dims=(
        Dim("group", description="channel group with its own factorisation"),
        Dim("row", description="(light, view, channel-in-group) stacked in C order"),
        Dim("component", description="singular component"),
        Dim("y", description="texel row"),
        Dim("x", description="texel column"),
        *DIRECTION_DIMS,
        Dim("channel", description="colour channel"),
    ),
    variables=(
        Var("U", ("group", "row", "component"), dtypes=_FLOATS, description="left factors"),
        Var(
            "S",
            ("group", "component"),
            dtypes=("float64", "float32"),
            description="singular values",
        ),
        Var(
            "V",
            ("group", "component", "y", "x"),
            dtypes=_FLOATS,
            description="right factors (unit rows), one image per component",
        ),
        Var(
            "rank",
            ("group",),
            dtypes=("int32", "int64"),
            description="components in use",
            counts_of="component",
        ),
        Var(
            "mean",
            ("group", "row"),
            dtypes=_FLOATS,
            required=False,
            description="per-row mean of a centred model",
        ),
        *DIRECTION_VARS,
        Var("channel", ("channel",), dtypes=(STRING,), coord=True, description="channel name"),
    ),
    attrs=(
        Attr("color_space", choices=COLOR_SPACES, description="space the factors reproduce"),
        Attr("color_model", "json", required=False, description="range-reduction coder config"),
        Attr("sampling", description="name of the direction sampling"),
        Attr("channels_per_group", "int", description="1 for DFMF, all channels for FMF"),
        Attr("source_file", required=False, description="file the data was read from"),
        Attr("reader", required=False, description="reader that produced the dataset"),
    ),
    chunks={"y": 128, "x": 128, "component": 16},
)


def from_numpy(
    U: Any,
    S: Any,
    V: Any,
    light_theta: Any,
    light_phi: Any,
    view_theta: Any,
    view_phi: Any,
    *,
    channel: tuple[str, ...] | list[str] = LINEAR_RGB_NAMES,
    rank: Any = None,
    mean: Any = None,
    color_space: str = "linear_rgb",
    sampling: str = "custom",
    **attrs: Any,
) -> xr.Dataset:
    """Build a validated ``btf_factors`` dataset.

    Parameters
    ----------
    U
        (group, row, component); ``row`` = light x view x channels-per-group.
    S
        (group, component) singular values.
    V
        (group, component, y, x) right factors.
    light_theta, light_phi, view_theta, view_phi
        Directions in radians.
    channel
        Channel names; their count must be a multiple of the group count.
    rank
        (group,) number of components in use; defaults to all.
    mean
        Optional (group, row) row means.

    Examples
    --------
    >>> import numpy as np
    >>> ds = from_numpy(np.zeros((3, 6, 2)), np.ones((3, 2)), np.zeros((3, 2, 4, 4)),
    ...                 [0, 1], [0, 0], [0, .5, 1], [0, 0, 0])
    >>> int(ds.attrs["channels_per_group"])
    1
    """
    from ..errors import SchemaError

    n_group, n_row, n_comp = np.shape(U)
    n_channel = len(channel)
    if n_channel % n_group:
        raise SchemaError(
            f"btf_factors: {n_channel} channels cannot be split into {n_group} groups"
        )
    cpg = n_channel // n_group
    expected_rows = len(light_theta) * len(view_theta) * cpg
    if n_row != expected_rows:
        raise SchemaError(
            f"btf_factors: variable 'U' has {n_row} rows, expected lights x views x "
            f"channels-per-group = {expected_rows}"
        )
    if rank is None:
        rank = np.full(n_group, n_comp, dtype=np.int32)
    return build_dataset(
        SCHEMA,
        {
            "U": U,
            "S": S,
            "V": V,
            "rank": np.asarray(rank, dtype=np.int32),
            "mean": mean,
            **direction_values(light_theta, light_phi, view_theta, view_phi),
            "channel": list(channel),
        },
        {"color_space": color_space, "sampling": sampling, "channels_per_group": cpg, **attrs},
    )

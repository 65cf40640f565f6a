"""Schema ``btf``: a measured or generated bidirectional texture function.

``reflectance(light, view, channel, y, x)`` holds one image per
(light, view) pair. The paper's BTF matrix B (rows = light x view x channel,
columns = texels) is a *view* of it: rows stack ``(light, view, channel)`` in
C order, columns stack ``(y, x)``. Row ``r`` is light ``r // (nv*nc)``,
view ``(r // nc) % nv``, channel ``r % nc``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..color_models import LINEAR_RGB_NAMES
from ._build import build_dataset
from ._directions import DIRECTION_DIMS, DIRECTION_VARS, direction_values
from ._spec import STRING, Attr, Dim, Schema, Var

if TYPE_CHECKING:
    import xarray as xr

#: Accepted values of the ``color_space`` attribute.
COLOR_SPACES = ("linear_rgb", "yuv_log", "yuv", "ycocg", "pca", "rgb_log", "spectral")

SCHEMA = Schema(
    kind="btf",
    version=1,
    description=(
        "A bidirectional texture function: one HDR image per (light, view) direction pair. "
        "Rows of the BTF matrix stack (light, view, channel); columns stack (y, x)."
    ),
    dims=(
        *DIRECTION_DIMS,
        Dim("channel", description="colour channel (R, G, B, or a range-reduced channel)"),
        Dim("y", description="texel row"),
        Dim("x", description="texel column"),
    ),
    variables=(
        Var(
            "reflectance",
            ("light", "view", "channel", "y", "x"),
            dtypes=("float32", "float16"),
            units="1",
            description="apparent BRDF value per texel (HDR, not clamped)",
        ),
        *DIRECTION_VARS,
        Var("channel", ("channel",), dtypes=(STRING,), coord=True, description="channel name"),
    ),
    attrs=(
        Attr("color_space", choices=COLOR_SPACES, description="space of the stored values"),
        Attr("sampling", description="name of the direction sampling, e.g. 'Dome I (151)'"),
        Attr("color_model", "json", required=False, description="range-reduction coder config"),
        Attr("device", required=False, description="acquisition device"),
        Attr(
            "sample_size_m",
            "floats",
            required=False,
            units="m",
            description="physical (height, width) of the sample",
        ),
        Attr(
            "image_origin",
            required=False,
            choices=("top-left", "bottom-left"),
            description="where texel (y=0, x=0) lies in the image",
        ),
        Attr("source_file", required=False, description="file the data was read from"),
        Attr("reader", required=False, description="reader that produced the dataset"),
    ),
    chunks={"light": 1, "view": 1, "y": 128, "x": 128},
)


def from_numpy(
    reflectance: Any,
    light_theta: Any,
    light_phi: Any,
    view_theta: Any,
    view_phi: Any,
    *,
    channel: tuple[str, ...] | list[str] = LINEAR_RGB_NAMES,
    color_space: str = "linear_rgb",
    sampling: str = "custom",
    **attrs: Any,
) -> xr.Dataset:
    """Build a validated ``btf`` dataset.

    Parameters
    ----------
    reflectance
        Array (numpy or dask) of shape (light, view, channel, y, x).
    light_theta, light_phi, view_theta, view_phi
        Directions in radians, shapes (light,) and (view,).
    channel
        Channel names.
    color_space
        One of :data:`COLOR_SPACES`.
    sampling
        Name of the direction sampling.
    **attrs
        Further attributes of the schema (``device``, ``sample_size_m``, ...).

    Returns
    -------
    xarray.Dataset

    Examples
    --------
    >>> import numpy as np
    >>> ds = from_numpy(np.ones((2, 3, 3, 4, 5), np.float32), [0, 1], [0, 0], [0, .5, 1], [0] * 3)
    >>> dict(ds.sizes)
    {'light': 2, 'view': 3, 'channel': 3, 'y': 4, 'x': 5}
    """
    return build_dataset(
        SCHEMA,
        {
            "reflectance": reflectance,
            **direction_values(light_theta, light_phi, view_theta, view_phi),
            "channel": list(channel),
        },
        {"color_space": color_space, "sampling": sampling, **attrs},
    )

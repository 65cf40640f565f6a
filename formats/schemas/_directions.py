"""The (light, view) direction axes that the BTF kinds share: dims, coordinates, values.

``btf`` and ``btf_factors`` declare the same two direction dimensions and four angle
coordinates; they are written once here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._spec import Dim, Var

_ANGLES: dict[str, Any] = dict(dtypes=("float64", "float32"), units="rad", coord=True)

#: The ``light`` and ``view`` dimensions.
DIRECTION_DIMS = (
    Dim("light", description="light direction"),
    Dim("view", description="view direction"),
)

#: The four angle coordinates [rad] of the directions.
DIRECTION_VARS = (
    Var("light_theta", ("light",), description="light polar angle", **_ANGLES),
    Var("light_phi", ("light",), description="light azimuth", **_ANGLES),
    Var("view_theta", ("view",), description="view polar angle", **_ANGLES),
    Var("view_phi", ("view",), description="view azimuth", **_ANGLES),
)


def direction_values(
    light_theta: Any, light_phi: Any, view_theta: Any, view_phi: Any
) -> dict[str, np.ndarray]:
    """``{name: float64 array}`` of the four angle coordinates [rad], for ``build_dataset``."""
    return {
        "light_theta": np.asarray(light_theta, dtype=np.float64),
        "light_phi": np.asarray(light_phi, dtype=np.float64),
        "view_theta": np.asarray(view_theta, dtype=np.float64),
        "view_phi": np.asarray(view_phi, dtype=np.float64),
    }

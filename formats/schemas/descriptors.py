"""Schema ``descriptors``: an index of image descriptors with saliency weights.

Each descriptor has its own feature dimensions, so GIST cells (8x8) and HOG
cells (23x23) never collide: ``gist(image, gist_cell, scale, orientation)``,
``nhog(image, hog_cell, hog_bin)``, ``spsift(image, pyramid_bin)`` and
``weights(image, weight_cell)`` (the saliency matrix of weights, Algorithm 1 of
de Melo et al.). The visual vocabulary and every extraction parameter are
stored with the index, so a query is always described like the database.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ._build import build_dataset
from ._spec import STRING, Attr, Dim, Schema, Var

if TYPE_CHECKING:
    import xarray as xr

_DESC = ("float32", "float16")

SCHEMA = Schema(
    kind="descriptors",
    version=1,
    description="Per-image descriptors, saliency weights, labels and the visual vocabulary.",
    dims=(
        Dim("image", description="indexed image"),
        Dim("gist_cell", description="GIST grid cell"),
        Dim("scale", description="Gabor scale"),
        Dim("orientation", description="Gabor orientation"),
        Dim("hog_cell", description="HOG cell"),
        Dim("hog_bin", description="HOG feature of a cell"),
        Dim("pyramid_bin", description="spatial-pyramid histogram bin"),
        Dim("weight_cell", description="cell of the saliency matrix of weights"),
        Dim("word", description="visual word"),
        Dim("sift_dim", size=128, description="SIFT descriptor component"),
    ),
    variables=(
        Var("label", ("image",), dtypes=(STRING,), coord=True, description="class label"),
        Var(
            "domain",
            ("image",),
            dtypes=(STRING,),
            coord=True,
            description="image domain (photo, sketch, art_painting, ...)",
        ),
        Var("source", ("image",), dtypes=(STRING,), coord=True, description="image path"),
        Var(
            "checksum",
            ("image",),
            dtypes=(STRING,),
            coord=True,
            description="SHA-256 of the image file",
        ),
        Var(
            "structure",
            ("image",),
            dtypes=(STRING,),
            coord=True,
            required=False,
            description="'' for an image with structure, else why it has none: constant, tiny",
        ),
        Var(
            "gist",
            ("image", "gist_cell", "scale", "orientation"),
            dtypes=_DESC,
            required=False,
            description="GIST energies",
        ),
        Var(
            "nhog",
            ("image", "hog_cell", "hog_bin"),
            dtypes=_DESC,
            required=False,
            description="normalised HOG (HOG minus its mean)",
        ),
        Var(
            "fhog",
            ("image", "hog_cell", "hog_bin"),
            dtypes=_DESC,
            required=False,
            description="Felzenszwalb HOG",
        ),
        Var(
            "spsift",
            ("image", "pyramid_bin"),
            dtypes=_DESC,
            required=False,
            description="dense-SIFT spatial-pyramid histogram",
        ),
        Var(
            "weights",
            ("image", "weight_cell"),
            dtypes=_DESC,
            required=False,
            description="saliency matrix of weights (cells in row-major order)",
        ),
        Var(
            "vocabulary",
            ("word", "sift_dim"),
            dtypes=("float32",),
            required=False,
            description="k-means visual vocabulary",
        ),
    ),
    attrs=(
        Attr("parameters", "json", description="every extraction parameter"),
        Attr("image_size", "int", description="side of the square images descriptors use"),
    ),
    chunks={"image": 256},
    require_one_of=("gist", "nhog", "fhog", "spsift"),
)


def from_numpy(
    label: Any,
    domain: Any,
    source: Any,
    checksum: Any,
    *,
    parameters: dict[str, Any],
    image_size: int = 200,
    **descriptors: Any,
) -> xr.Dataset:
    """Build a validated ``descriptors`` dataset.

    Parameters
    ----------
    label, domain, source, checksum
        (image,) strings.
    parameters
        Extraction parameters (stored as JSON).
    image_size
        Side of the square images the descriptors were computed on.
    **descriptors
        ``gist``, ``nhog``, ``fhog``, ``spsift``, ``weights``, ``vocabulary``.

    Examples
    --------
    >>> import numpy as np
    >>> ds = from_numpy(["dog"], ["photo"], ["a.jpg"], ["0" * 64], parameters={"k": 1},
    ...                 nhog=np.zeros((1, 529, 31)))
    >>> ds.nhog.dtype
    dtype('float32')
    """
    return build_dataset(
        SCHEMA,
        {
            "label": np.asarray(label, dtype=str),
            "domain": np.asarray(domain, dtype=str),
            "source": np.asarray(source, dtype=str),
            "checksum": np.asarray(checksum, dtype=str),
            **descriptors,
        },
        {"parameters": parameters, "image_size": int(image_size)},
    )

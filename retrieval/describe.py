"""Everything the index stores about one image: descriptors, raw matrix of weights, parameters.

:class:`Parameters` holds every extraction setting (stored as JSON with the
index, so a query is always described like the database).
:func:`describe_image` computes, for one image resized to ``image_size``:
GIST ``(gist_cell, scale, orientation)``, FHOG / NHOG ``(hog_cell, hog_bin)``,
the dense SIFT of the pyramid (turned into SP-SIFT once a vocabulary exists)
and the raw matrices of weights (Algorithm 1 with T = 0) of every grid the
descriptors need, concatenated along ``weight_cell``:

* ``grid``: N x N (8 x 8) over the whole image -- GIST cells and the
  VA-SP-SIFT keypoint filter;
* ``hog``: one weight per HOG cell (25 x 25 over the whole 200 px image with
  the paper's ``hog_grid="vlfeat"``; 23 x 23 over pixels 8..192 with ``"voc"``).

Thresholds (0.2 SP-SIFT, 0 GIST, 0.3 NHOG, section 4.2) are applied at query
time with :func:`retrieval.weights.apply_threshold`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import numpy as np
from cgstore.formats.errors import ParameterError, SchemaError

from .fhog import HOG_GRIDS, fhog, hog_grid, hog_weight_region, nhog
from .gist import GIST_GREYS, gist
from .imageio import resize_square
from .saliency import saliency_model
from .sift_pyramid import dense_sift, sp_sift
from .weights import apply_threshold, matrix_of_weights

#: Descriptors an index can hold.
DESCRIPTORS = ("spsift", "gist", "nhog", "fhog")

#: Similarity of each descriptor (metric names of :mod:`retrieval.search`).
METRIC_OF = {
    "spsift": "intersection",
    "gist": "sqeuclidean",
    "nhog": "canberra",
    "fhog": "canberra",
}

#: Settings an index written before they existed was built with (read back by ``from_json``).
LEGACY_PARAMETERS: dict[str, Any] = {
    "gist_grey": "luminance",
    "gist_rescale": False,
    "hog_grid": "voc",
    "gbvs_release": False,
}

#: Which weight grid each descriptor uses.
GRID_OF = {"spsift": "grid", "gist": "grid", "nhog": "hog", "fhog": "hog"}


@dataclass(frozen=True)
class Parameters:
    """Every extraction parameter of an index (defaults: de Melo et al., section 4.2).

    Attributes
    ----------
    image_size
        Side the images are resized to, pixels (200).
    descriptors
        Descriptors to compute, from :data:`DESCRIPTORS`.
    saliency
        Saliency model (``"gbvs"`` or ``"spectral"``).
    gbvs_release
        GBVS as the MATLAB release runs it (``A.^1.5``, border attenuation);
        ``False``: the paper's graph normalisation, no border attenuation.
    weight_grid
        N of the N x N matrix of weights for GIST and VA-SP-SIFT (8).
    thresholds
        T of Algorithm 1 per descriptor.
    gist_grid, gist_orientations, gist_fc, gist_boundary_extension
        GIST settings (8 x 8 cells, 4 scales x 8 orientations, fc 4, 32 px padding).
    gist_grey, gist_rescale
        GIST's grey image: LMgist's mean of RGB rescaled to 0-255 (``"mean"``,
        ``True``) or luminance as is (``"luminance"``, ``False``).
    hog_cell
        FHOG cell side, pixels (8).
    hog_grid
        ``"vlfeat"``: vl_hog's 25 x 25 cells on 200 px (the paper's 625);
        ``"voc"``: voc-release / dlib's 23 x 23 (border cells dropped).
    sift_patch, sift_step, words, pyramid_levels
        Dense SIFT patch and grid spacing (16, 8 px), vocabulary size (400) and
        spatial-pyramid levels (3).
    vocab_images, vocab_sample, vocab_seed, vocab_max_iter
        Images and descriptors sampled to train the vocabulary, seed, k-means cap.
    dtype
        Storage dtype of the descriptors (``float32`` or ``float16``).
    """

    image_size: int = 200
    descriptors: tuple[str, ...] = ("spsift", "gist", "nhog")
    saliency: str = "gbvs"
    gbvs_release: bool = True
    weight_grid: int = 8
    thresholds: dict[str, float] = field(
        default_factory=lambda: {"spsift": 0.2, "gist": 0.0, "nhog": 0.3, "fhog": 0.3}
    )
    gist_grid: int = 8
    gist_orientations: tuple[int, ...] = (8, 8, 8, 8)
    gist_fc: float = 4.0
    gist_boundary_extension: int = 32
    gist_grey: str = "mean"
    gist_rescale: bool = True
    hog_cell: int = 8
    hog_grid: str = "vlfeat"
    sift_patch: int = 16
    sift_step: int = 8
    words: int = 400
    pyramid_levels: int = 3
    vocab_images: int = 200
    vocab_sample: int = 50_000
    vocab_seed: int = 0
    vocab_max_iter: int = 25
    dtype: str = "float32"

    def __post_init__(self) -> None:
        unknown = sorted(set(self.descriptors) - set(DESCRIPTORS))
        if unknown or not self.descriptors:
            raise SchemaError(
                f"unknown descriptor(s) {', '.join(unknown) or '(none given)'}; "
                f"expected some of {', '.join(DESCRIPTORS)}"
            )
        if self.dtype not in ("float32", "float16"):
            raise SchemaError(f"descriptor dtype must be float32 or float16, got {self.dtype!r}")
        saliency_model(self.saliency)  # raises on an unknown model
        if self.hog_grid not in HOG_GRIDS:
            raise ParameterError(
                f"hog_grid must be one of {', '.join(HOG_GRIDS)}, got {self.hog_grid!r}"
            )
        if self.gist_grey not in GIST_GREYS:
            raise ParameterError(
                f"gist_grey must be one of {', '.join(GIST_GREYS)}, got {self.gist_grey!r}"
            )

    def saliency_function(self) -> Callable[[np.ndarray], np.ndarray]:
        """The saliency model with this index's settings."""
        fn = saliency_model(self.saliency)
        if self.saliency == "gbvs" and not self.gbvs_release:
            return partial(fn, normalisation="graph", border_orientation_px=0, border_master_px=0)
        return fn

    def weight_layout(self) -> dict[str, dict[str, Any]]:
        """Offset, grid side and pixel region of each weight grid along ``weight_cell``."""
        s = self.image_size
        rows, _ = hog_grid(s, s, self.hog_cell, self.hog_grid)
        return {
            "grid": {"offset": 0, "grid": self.weight_grid, "region": [0, s, 0, s]},
            "hog": {
                "offset": self.weight_grid**2,
                "grid": rows,
                "region": list(hog_weight_region(s, s, self.hog_cell, self.hog_grid)),
            },
        }

    def n_weight_cells(self) -> int:
        """Length of the ``weight_cell`` dimension."""
        lay = self.weight_layout()["hog"]
        return int(lay["offset"] + lay["grid"] ** 2)

    def to_json(self) -> dict[str, Any]:
        """The JSON document stored in the index's ``parameters`` attribute."""
        d = asdict(self)
        d["weight_layout"] = self.weight_layout()
        d["metric_of"] = {k: METRIC_OF[k] for k in self.descriptors}
        d["hog_grid_convention"] = (
            "round(side/cell) cells (vl_hog): 25x25 on 200 px"
            if self.hog_grid == "vlfeat"
            else "round(side/cell)-2 cells (border dropped): 23x23 on 200 px"
        )
        d["gist_boundary"] = "symmetric padding (LMgist)"
        return d

    @classmethod
    def from_json(cls, doc: dict[str, Any] | str) -> Parameters:
        """Rebuild from :meth:`to_json` output (derived keys are ignored)."""
        if isinstance(doc, str):
            doc = json.loads(doc)
        names = set(cls.__dataclass_fields__)
        kw = {**LEGACY_PARAMETERS, **{k: v for k, v in doc.items() if k in names}}
        for key in ("descriptors", "gist_orientations"):
            if key in kw:
                kw[key] = tuple(kw[key])
        return cls(**kw)

    def same_extraction(self, other: Parameters) -> bool:
        """Whether two parameter sets describe images identically (resuming is safe)."""
        a, b = asdict(self), asdict(other)
        return a == b


def raw_weights(saliency: np.ndarray, params: Parameters) -> np.ndarray:
    """All grids' matrices of weights with T = 0, concatenated: (n_weight_cells,) float64."""
    parts = []
    for lay in params.weight_layout().values():
        parts.append(
            matrix_of_weights(saliency, lay["grid"], 0.0, region=tuple(lay["region"])).ravel()
        )
    return np.concatenate(parts)


def query_weights(
    weights_row: np.ndarray, descriptor: str, params: Parameters, threshold: float | None = None
) -> np.ndarray:
    """The thresholded weights of one descriptor's cells from a stored ``weights`` row.

    Returns
    -------
    numpy.ndarray
        (grid * grid,) float64, row-major cells.
    """
    lay = params.weight_layout()[GRID_OF[descriptor]]
    n = lay["grid"] ** 2
    raw = np.asarray(weights_row, dtype=np.float64)[lay["offset"] : lay["offset"] + n]
    t = params.thresholds.get(descriptor, 0.0) if threshold is None else threshold
    return apply_threshold(raw, t)


def gist_of(img: np.ndarray, params: Parameters) -> np.ndarray:
    """GIST (cells, scales, orientations) of a resized image with the settings of ``params``."""
    return gist(
        img,
        grid=params.gist_grid,
        orientations_per_scale=tuple(params.gist_orientations),
        prefilter_fc=params.gist_fc,
        boundary_extension=params.gist_boundary_extension,
        grey=params.gist_grey,
        rescale=params.gist_rescale,
    )


def describe_image(
    image: np.ndarray,
    params: Parameters,
    vocabulary: np.ndarray | None = None,
    *,
    keep_sift: bool = False,
) -> dict[str, Any]:
    """Descriptors of one image.

    Parameters
    ----------
    image
        (H, W[, 3]) image of any size (resized to ``params.image_size``).
    params
        Extraction parameters.
    vocabulary
        (words, 128) visual words; without it ``spsift`` is left out.
    keep_sift
        Also return the dense SIFT keypoints and descriptors (``"sift"``).

    Returns
    -------
    dict
        ``saliency`` (S, S) map, ``weights`` (n_weight_cells,), and the
        requested descriptors: ``gist`` (cells, scales, orientations),
        ``nhog``/``fhog`` (cells, 31), ``spsift`` (bins,).
    """
    img = resize_square(image, params.image_size)
    sal = params.saliency_function()(img)
    out: dict[str, Any] = {"saliency": sal, "weights": raw_weights(sal, params)}
    if "gist" in params.descriptors:
        out["gist"] = gist_of(img, params)
    if "nhog" in params.descriptors or "fhog" in params.descriptors:
        h = fhog(img, params.hog_cell, params.hog_grid)
        h = h.reshape(-1, h.shape[-1])
        if "fhog" in params.descriptors:
            out["fhog"] = h
        if "nhog" in params.descriptors:
            out["nhog"] = nhog(h)
    if "spsift" in params.descriptors or keep_sift:
        kps, desc = dense_sift(img, patch=params.sift_patch, step=params.sift_step)
        if keep_sift:
            out["sift"] = (kps, desc)
        if vocabulary is not None and "spsift" in params.descriptors:
            out["spsift"] = sp_sift(
                kps, desc, vocabulary, img.shape[:2], levels=params.pyramid_levels
            )
    return out


def va_sp_sift(
    image: np.ndarray, weights_row: np.ndarray, params: Parameters, vocabulary: np.ndarray
) -> np.ndarray:
    """VA-SP-SIFT (Algorithm 2) of an image given its stored raw weights row."""
    img = resize_square(image, params.image_size)
    kps, desc = dense_sift(img, patch=params.sift_patch, step=params.sift_step)
    g = params.weight_layout()["grid"]["grid"]
    w = query_weights(weights_row, "spsift", params).reshape(g, g)
    return sp_sift(kps, desc, vocabulary, img.shape[:2], levels=params.pyramid_levels, weights=w)

"""Constraint sets of BTF enlargement (sec. 3.2): which images, their values, their rows in U_S.

- ``"top"``: the top light, top view image;
- ``"random10"``: top plus nine random (light, view) pairs;
- ``"mean"``: the mean colour image of Eq. 10, the top view averaged over
  every light in linear RGB (as a photograph under diffuse light), then coded.

The images are read in one streaming pass over the stored BTF and coded with
the sample's range reduction; :meth:`ConstraintSet.matrix` gives the rows
``A`` of the sample basis with ``A z ~ c`` for a texel's component vector z
(for the mean image the mean of the log-coded top-view rows, which differs
from the log of the linear mean by Jensen's inequality).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats.errors import ParameterError

if TYPE_CHECKING:
    from .regions import Region

#: Constraint sets of the paper (Table 1 rows).
CONSTRAINT_KINDS = ("top", "random10", "mean")

#: How the mean colour image is formed from the top view's images under every light:
#: ``"average"`` (sec. 3.2's text: "averaging", in linear RGB, then coded), ``"sum"``
#: (Eq. 10 as printed: a sum over the lights, then coded; log Y larger by ln(lights))
#: and ``"coded"`` (the average of the coded images: what ``A z`` forms exactly).
MEAN_COLOUR_DEFINITIONS = ("average", "sum", "coded")


@dataclass
class ConstraintSet:
    """Constraint images and their rows in the sample basis.

    Attributes
    ----------
    kind
        ``"top"``, ``"random10"`` or ``"mean"``.
    pairs
        (light, view) index pairs of the images; for ``"mean"`` the view and
        ``light = -1`` (all lights).
    weights
        (images, light * view) weights of the (light, view) rows forming each
        image (one-hot for a photograph, ``1 / lights`` on the top view for
        the mean image).
    images
        (images * channel, H, W) coded constraint values over the target.
    sample_images
        (images * channel, h, w) the same over the sample region (``C_S``).
    """

    kind: str
    pairs: list[tuple[int, int]]
    weights: np.ndarray
    images: np.ndarray
    sample_images: np.ndarray

    def matrix(self, U: np.ndarray, n_channels: int) -> np.ndarray:
        """``A`` (images * channel, k): weighted rows of ``U`` per image and channel."""
        n_lv = self.weights.shape[1]
        k = U.shape[1]
        Ulv = U.reshape(n_lv, n_channels, k)
        A = np.einsum("il,lck->ick", self.weights, Ulv)
        return A.reshape(-1, k)


def top_index(theta: np.ndarray) -> int:
    """Index of the direction closest to the normal (smallest polar angle)."""
    return int(np.argmin(np.asarray(theta)))


def constraint_pairs(
    kind: str,
    light_theta: np.ndarray,
    view_theta: np.ndarray,
    *,
    n_random: int = 9,
    seed: int = 0,
) -> list[tuple[int, int]]:
    """(light, view) pairs of a constraint set; ``"mean"`` gives ``[(-1, top_view)]``.

    Examples
    --------
    >>> constraint_pairs("top", np.array([0.5, 0.0]), np.array([0.0, 0.3]))
    [(1, 0)]
    >>> len(constraint_pairs("random10", np.zeros(4), np.zeros(5), seed=1))
    10
    """
    if kind not in CONSTRAINT_KINDS:
        raise ParameterError(
            f"unknown constraint set {kind!r}; choose from {', '.join(CONSTRAINT_KINDS)}"
        )
    lt, vt = top_index(light_theta), top_index(view_theta)
    if kind == "top":
        return [(lt, vt)]
    if kind == "mean":
        return [(-1, vt)]
    nl, nv = len(light_theta), len(view_theta)
    others = np.setdiff1d(np.arange(nl * nv), [lt * nv + vt])
    if others.size < n_random:
        raise ParameterError(
            f"random constraints need {n_random} (light, view) pairs besides the top one, "
            f"the sampling has only {others.size}"
        )
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(others, size=n_random, replace=False))
    return [(lt, vt)] + [(int(p // nv), int(p % nv)) for p in pick]


def read_constraint_images(
    path: str | os.PathLike,
    group: str | None,
    pairs: list[tuple[int, int]],
    regions: list[Region],
    color_model: dict[str, Any],
    *,
    mean_colour: str = "average",
    max_bytes: int = 64 * 2**20,
) -> list[np.ndarray]:
    """Coded constraint images over each region, in one streaming pass over texel rows.

    Only the (light, view) images of ``pairs`` are read, over the rows and
    columns the regions span (from a ``btf_factors`` store: only their rows of
    U and the tiles of V, :class:`.source.BTFSource`).

    ``mean_colour`` (:data:`MEAN_COLOUR_DEFINITIONS`) says how a pair with
    light -1 (the mean colour image of that view, Eq. 10) is formed.

    Returns
    -------
    list of numpy.ndarray
        Per region: (images * channel, h, w) float64, coded.
    """
    from cgstore.formats.color_models import color_model_from_config

    from .source import BTFSource

    model = color_model_from_config(color_model)
    src = BTFSource.open(path, group)
    y0 = min(r.y0 for r in regions)
    y1 = max(r.y0 + r.h for r in regions)
    x0 = min(r.x0 for r in regions)
    x1 = max(r.x0 + r.w for r in regions)
    xs = slice(x0, x1)
    nc = src.n_channel
    if mean_colour not in MEAN_COLOUR_DEFINITIONS:
        raise ParameterError(
            f"unknown mean colour definition {mean_colour!r}; choose "
            f"{'|'.join(MEAN_COLOUR_DEFINITIONS)}"
        )
    coded = np.empty((len(pairs), nc, y1 - y0, x1 - x0), np.float64)
    for i, (li, vi) in enumerate(pairs):
        lights = None if li < 0 else [li]
        for a, b, block in src.iter_rows(
            y0, y1, xs, lights=lights, views=[vi], max_bytes=max_bytes
        ):
            images = block[:, 0]  # (lights, channel, rows, x)
            if li >= 0:
                value = model.encode(images[0], axis=0)
            elif mean_colour == "coded":
                value = model.encode(images, axis=1).mean(axis=0)
            elif mean_colour == "sum":
                value = model.encode(images.sum(axis=0), axis=0)
            else:
                value = model.encode(images.mean(axis=0), axis=0)
            coded[i, :, a - y0 : b - y0] = value
    out = []
    for r in regions:
        img = coded[:, :, r.y0 - y0 : r.y0 - y0 + r.h, r.x0 - x0 : r.x0 - x0 + r.w]
        out.append(np.ascontiguousarray(img.reshape(-1, r.h, r.w)))
    return out

"""Sparse measurements: the plan's images, from a store or from memory, range-reduced per block.

A measurement has ``shape`` = (ny, nx) and ``read(y0, y1)`` returning the
(n_s, channels, y1 - y0, nx) coded float64 images of texel rows ``y0:y1`` in
plan order; both kinds are picklable so Dask workers read their own blocks.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError, where

from .sampling_plans import Plan


@dataclass(frozen=True)
class StoredMeasurement:
    """The plan's images read from a stored ``btf`` (a full BTF or one holding those directions).

    Attributes
    ----------
    path, group
        The store and its ``btf`` group.
    light, view
        (n_s,) indices into the stored light and view dims, in plan order.
    color_model
        Range reduction to apply to linear data (``None``: use as stored).
    """

    path: str
    group: str
    light: tuple[int, ...]
    view: tuple[int, ...]
    color_model: dict[str, Any] | None
    shape: tuple[int, int]  # (ny, nx)
    color_space: str = "linear_rgb"

    def read(self, y0: int, y1: int) -> np.ndarray:
        """(n_s, channels, y1 - y0, nx) coded float64 images of texel rows ``y0:y1``."""
        from cgstore.formats.storage import open_store

        light = np.asarray(self.light)
        view = np.asarray(self.view)
        with open_store(self.path) as f:  # HDF5 or Zarr, path or URL
            dset = f[self.group]["reflectance"]
            nc, nx = dset.shape[2], dset.shape[4]
            out = np.empty((light.size, nc, y1 - y0, nx), np.float64)
            for li in np.unique(light):
                idx = np.nonzero(light == li)[0]
                views = view[idx]
                order = np.argsort(views)
                block = dset[int(li), views[order].tolist(), :, y0:y1, :]
                out[idx[order]] = block
        if not np.all(np.isfinite(out)):
            raise NumericalError(
                f"{where(self.path, self.group, 'reflectance')}: measured images of rows "
                f"{y0}:{y1} hold NaN or Inf"
            )
        if self.color_model is not None:
            from cgstore.formats.color_models import color_model_from_config

            out = color_model_from_config(self.color_model).encode(out, axis=1)
        return out


@dataclass(frozen=True)
class ArrayMeasurement:
    """The plan's images held in memory: (n_s, channels, ny, nx), linear or coded."""

    images: np.ndarray
    color_model: dict[str, Any] | None

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.images.shape[2]), int(self.images.shape[3]))

    def read(self, y0: int, y1: int) -> np.ndarray:
        out = np.asarray(self.images[:, :, y0:y1], np.float64)
        if not np.all(np.isfinite(out)):
            raise NumericalError(f"measured images of rows {y0}:{y1} hold NaN or Inf")
        if self.color_model is not None:
            from cgstore.formats.color_models import color_model_from_config

            out = color_model_from_config(self.color_model).encode(out, axis=1)
        return out


def stored_measurement(
    path: str | os.PathLike, group: str | None, model: Any, plan: Plan, *, atol_rad: float = 1e-4
) -> StoredMeasurement:
    """Locate the plan's (light, view) directions in a stored ``btf`` by their angles.

    Raises
    ------
    ParameterError
        A planned direction is not in the store (within ``atol_rad``), or the
        data's colour space does not match the basis.
    """
    from cgstore.btfstore.sampling import Sampling, angular_distance, nearest_directions
    from cgstore.formats import store

    path = os.fspath(path)
    group = store.resolve_group(path, group)
    ds = store.open_dataset(path, group)
    try:
        space = str(ds.attrs.get("color_space"))
        found = {}
        for kind in ("light", "view"):
            have = Sampling(kind, ds[f"{kind}_theta"].values, ds[f"{kind}_phi"].values)
            idx = getattr(plan, kind)
            want = Sampling(
                kind, getattr(model, f"{kind}_theta")[idx], getattr(model, f"{kind}_phi")[idx]
            )
            near = nearest_directions(have, want.theta, want.phi)
            err = angular_distance(have.subset(near), want)
            if np.any(err > atol_rad):
                bad = int(np.argmax(err))
                raise ParameterError(
                    f"{where(path, group)}: planned {kind} direction (theta "
                    f"{np.degrees(want.theta[bad]):.2f} deg, phi {np.degrees(want.phi[bad]):.2f} "
                    f"deg) is not measured (nearest is {np.degrees(err[bad]):.2f} deg away)"
                )
            found[kind] = tuple(int(i) for i in near)
        shape = (int(ds.sizes["y"]), int(ds.sizes["x"]))
    finally:
        ds.close()
    config = model.color_model
    if space != "linear_rgb":
        if config is not None and space != _space_of(config):
            raise ParameterError(
                f"{where(path, group)}: measurement is in {space!r}, the basis models "
                f"{_space_of(config)!r} values of linear RGB data"
            )
        config = None
    return StoredMeasurement(path, group, found["light"], found["view"], config, shape, space)


def _space_of(config: dict[str, Any]) -> str:
    from cgstore.formats.color_models import color_model_from_config

    return color_model_from_config(config).color_space

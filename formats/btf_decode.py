"""Decoding ``btf_factors`` back to reflectance, lazily or for a requested subset.

For channel group ``g`` with rank ``r`` the BTF matrix block is
``B_g = U[g, :, :r] @ diag(S[g, :r]) @ V[g, :r] (+ mean[g])``, rows stacking
(light, view, channel-in-group) in C order, columns (y, x). Stacking the
groups along the channel axis and undoing the colour model recorded in
``color_model`` gives ``reflectance(light, view, channel, y, x)`` in linear
RGB (or the stored spectral channels).

- :func:`decode_dataset` turns a ``btf_factors`` dataset into a lazy ``btf``
  dataset (dask); it is the decoder for the xarray backend.
- :func:`decode_factors` reads a store file with h5py and decodes only some
  directions, a region and the first components, reading only the rows of U,
  the tile of V and the components that request touches.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .color_models import ColorModel, color_model_from_config, get_color_model
from .errors import FormatError, SchemaError, where
from .regions import check_region, parse_region

if TYPE_CHECKING:
    import dask.array as da
    import xarray as xr

Index = int | slice | Sequence[int] | np.ndarray | None

_BY_SPACE = {"linear_rgb": "rgb", "spectral": "rgb", "yuv": "yuv", "ycocg": "ycocg"}
_BY_SPACE["yuv_log"] = "yuv_log"


def model_of(attrs: dict[str, Any], file: object = None, group: str | None = None) -> ColorModel:
    """The colour model a btf/btf_factors dataset records (config first, then color_space)."""
    raw = attrs.get("color_model")
    if raw is not None:
        if isinstance(raw, bytes):
            raw = raw.decode()
        return color_model_from_config(raw if isinstance(raw, str) else json.dumps(raw))
    space = str(attrs.get("color_space", "linear_rgb"))
    if space not in _BY_SPACE:
        raise FormatError(f"{where(file, group)}: no colour model for color_space {space!r}")
    return get_color_model(_BY_SPACE[space])


def _decoded_space(model: ColorModel, n_channels: int) -> str:
    return "spectral" if n_channels > 3 else "linear_rgb"


def decode_dataset(ds: Any, *, dtype: Any = np.float32, light_chunk: int = 1) -> xr.Dataset:
    """Rebuild a lazy ``btf`` dataset from a ``btf_factors`` dataset.

    Parameters
    ----------
    ds
        A ``btf_factors`` dataset (numpy- or dask-backed, e.g. opened with
        ``chunks={}``).
    dtype
        Floating dtype of the reconstruction (computed in that precision).
    light_chunk
        Lights per dask block; blocks hold all views, all channels and one
        storage tile of V (y, x).

    Returns
    -------
    xarray.Dataset
        A ``btf`` dataset whose ``reflectance`` (light, view, channel, y, x)
        is a dask array in linear values; nothing is computed yet.

    Examples
    --------
    >>> import numpy as np
    >>> from cgstore.formats.schemas import btf_factors
    >>> f = btf_factors.from_numpy(np.ones((3, 2, 1)), np.ones((3, 1)), np.ones((3, 1, 2, 2)),
    ...                            [0.0, 0.5], [0, 0], [0.0], [0.0])
    >>> out = decode_dataset(f)
    >>> out.reflectance.shape, float(out.reflectance.max())
    ((2, 1, 3, 2, 2), 1.0)
    """
    import dask.array as da

    from .schemas import btf

    if ds.attrs.get("cgstore_kind") != "btf_factors":
        raise SchemaError(
            f"decode_dataset expects a 'btf_factors' dataset, got {ds.attrs.get('cgstore_kind')!r}"
        )
    n_l, n_v = int(ds.sizes["light"]), int(ds.sizes["view"])
    cpg = int(np.ravel(ds.attrs["channels_per_group"])[0])
    height, width = int(ds.sizes["y"]), int(ds.sizes["x"])
    ranks = np.asarray(ds["rank"].values, dtype=np.int64)
    model = model_of(ds.attrs)
    dtype = np.dtype(dtype)

    def lazy(name: str) -> da.Array:
        data = ds[name].data
        return data if isinstance(data, da.Array) else da.from_array(np.asarray(data))

    U, S, V = lazy("U"), lazy("S"), lazy("V")
    mean = lazy("mean") if "mean" in ds.variables else None
    tile_y = V.chunks[2][0] if isinstance(ds["V"].data, da.Array) else min(height, 128)
    tile_x = V.chunks[3][0] if isinstance(ds["V"].data, da.Array) else min(width, 128)
    groups = []
    for g, r in enumerate(ranks):
        r = int(r)
        us = (U[g, :, :r].astype(dtype) * S[g, :r].astype(dtype)).reshape(n_l, n_v, cpg, r)
        us = us.rechunk((light_chunk, n_v, cpg, r))
        vg = V[g, :r].astype(dtype).rechunk((r, tile_y, tile_x))
        block = da.tensordot(us, vg, axes=([3], [0]))  # (light, view, cpg, y, x)
        if mean is not None:
            m = mean[g].astype(dtype).reshape(n_l, n_v, cpg)
            block = block + m.rechunk((light_chunk, n_v, cpg))[..., None, None]
        groups.append(block)
    coded = da.concatenate(groups, axis=2) if len(groups) > 1 else groups[0]
    coded = coded.rechunk({2: -1})
    refl = coded if model.name == "rgb" else model.decode(coded, axis=2)
    refl = refl.astype(dtype)
    keep = ("sampling", "source_file", "reader", "device", "sample_size_m", "image_origin")
    attrs = {k: ds.attrs[k] for k in keep if k in ds.attrs}
    attrs["reader"] = "btf_decode"
    attrs["decoded_from"] = "btf_factors"
    attrs["decoded_color_model"] = json.dumps(model.config())
    channel = model.decoded_names([str(c) for c in ds["channel"].values])
    return btf.from_numpy(
        refl,
        ds["light_theta"].values,
        ds["light_phi"].values,
        ds["view_theta"].values,
        ds["view_phi"].values,
        channel=channel,
        color_space=_decoded_space(model, len(channel)),
        **attrs,
    )


def _indices(sel: Index, n: int, what: str) -> np.ndarray:
    if sel is None:
        return np.arange(n)
    if isinstance(sel, slice):
        return np.arange(n)[sel]
    idx = np.atleast_1d(np.asarray(sel))
    if idx.dtype.kind not in "iu":
        raise FormatError(f"decode_factors: {what} must be integer indices, got {idx.dtype}")
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise FormatError(f"decode_factors: {what} {idx.tolist()} out of range 0..{n - 1}")
    return idx % n


def _region(region: Any, height: int, width: int, location: str) -> tuple[slice, slice]:
    if region is None:
        return slice(0, height), slice(0, width)
    reg = parse_region(region)
    check_region(reg, height, width, "region", location)
    return reg.ys, reg.xs


def _read_rows(dset: Any, g: int, rows: np.ndarray, k: int) -> np.ndarray:
    """U[g, rows, :k] reading only the needed rows (h5py needs increasing indices)."""
    order = np.argsort(rows, kind="stable")
    uniq, inverse = np.unique(rows[order], return_inverse=True)
    if uniq.size == dset.shape[1]:
        part = dset[g, :, :k]
    elif uniq.size and uniq[-1] - uniq[0] + 1 == uniq.size:
        part = dset[g, int(uniq[0]) : int(uniq[-1]) + 1, :k]
    else:
        part = dset[g, uniq.tolist(), :k]
    out = np.empty((rows.size, k), part.dtype)
    out[order] = part[inverse]
    return out


def decode_factors(
    path: str | os.PathLike,
    group: str,
    lights: Index = None,
    views: Index = None,
    region: Any = None,
    components: int | None = None,
    *,
    dtype: Any = np.float32,
) -> np.ndarray:
    """Decode a subset of a stored ``btf_factors`` dataset, reading only what it needs.

    Parameters
    ----------
    path
        Store file.
    group
        Group of a ``btf_factors`` dataset (e.g. ``"btf/leather01"``).
    lights, views
        Light and view indices (int, slice or sequence; default all).
    region
        Texel region ``x0,y0,w,h`` (text, 4-tuple or :class:`~.regions.Region`,
        see :mod:`formats.regions`); default the whole texture.
    components
        Use only the first ``components`` components of each group (default
        each group's rank).
    dtype
        Floating dtype of the result (accumulation is float64).

    Returns
    -------
    numpy.ndarray
        (lights, views, channel, y, x) linear reflectance, unit 1.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf_factors
    >>> from cgstore.formats.store import write_datasets
    >>> f = btf_factors.from_numpy(np.ones((3, 2, 1)), np.ones((3, 1)), np.ones((3, 1, 2, 2)),
    ...                            [0.0, 0.5], [0, 0], [0.0], [0.0])
    >>> path = os.path.join(tempfile.mkdtemp(), "f.h5")
    >>> _ = write_datasets(path, {"btf/f": f})
    >>> decode_factors(path, "btf/f", lights=[1], region=(0, 0, 2, 1)).shape
    (1, 1, 3, 1, 2)
    """
    from .schemas._validate import bound_problems
    from .schemas.btf_factors import SCHEMA
    from .storage import open_store
    from .store import resolve_group

    group = resolve_group(path, group)
    with open_store(path) as f:  # HDF5 or Zarr, path or URL
        g_obj = f[group]
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g_obj.attrs.items()}
        if attrs.get("cgstore_kind") != "btf_factors":
            raise SchemaError(
                f"{where(path, group)}: expected a 'btf_factors' dataset, found "
                f"{attrs.get('cgstore_kind')!r}"
            )
        U, S, V = g_obj["U"], g_obj["S"], g_obj["V"]
        n_groups = U.shape[0]
        n_l, n_v = g_obj["light_theta"].shape[0], g_obj["view_theta"].shape[0]
        cpg = int(np.ravel(attrs["channels_per_group"])[0])
        height, width = V.shape[2], V.shape[3]
        ranks = np.asarray(g_obj["rank"][...])
        problems = bound_problems(ranks, SCHEMA.var("rank"), V.shape[1], where(path, group, "rank"))
        if problems:
            raise SchemaError(problems[0])
        ranks = ranks.astype(np.int64)
        li = _indices(lights, n_l, "lights")
        vi = _indices(views, n_v, "views")
        ys, xs = _region(region, height, width, where(path, group))
        if components is not None and int(components) < 1:
            raise FormatError(f"decode_factors: components must be >= 1, got {components}")
        base = ((li[:, None] * n_v + vi[None, :]) * cpg)[..., None] + np.arange(cpg)
        rows = base.reshape(-1)
        ny, nx = ys.stop - ys.start, xs.stop - xs.start
        coded = np.empty((li.size, vi.size, n_groups * cpg, ny, nx), np.float64)
        has_mean = "mean" in g_obj
        for g in range(n_groups):
            k = int(ranks[g]) if components is None else min(int(components), int(ranks[g]))
            u = _read_rows(U, g, rows, k).astype(np.float64)
            s = np.asarray(S[g, :k], np.float64)
            v = np.asarray(V[g, :k, ys, xs], np.float64).reshape(k, -1)
            block = (u * s) @ v
            if has_mean:
                mean_row = np.asarray(g_obj["mean"][g, :], np.float64)[rows]
                block += mean_row[:, None]
            coded[:, :, g * cpg : (g + 1) * cpg] = block.reshape(li.size, vi.size, cpg, ny, nx)
    model = model_of(attrs, path, group)
    out = coded if model.name == "rgb" else model.decode(coded, axis=2)
    if not np.all(np.isfinite(out)):
        from .errors import NumericalError

        raise NumericalError(f"{where(path, group, 'reflectance')}: decoding produced NaN/Inf")
    return out.astype(dtype)


def decoded_btf(
    path: str | os.PathLike,
    group: str | None = None,
    lights: Index = None,
    views: Index = None,
    region: Any = None,
    components: int | None = None,
    *,
    dtype: Any = np.float32,
) -> xr.Dataset:
    """A decoded subset of a stored ``btf_factors`` dataset, as a validated ``btf`` dataset.

    What ``cgstore btf decode`` writes: :func:`decode_factors` of the subset with
    its directions, channel names (the colour model's decoded names: ``R, G, B``
    for linear RGB, the same as ``engine="cgstore"`` gives) and provenance.

    Parameters
    ----------
    path, group
        Store and ``btf_factors`` group (``None``: the store's only dataset).
    lights, views
        Light and view indices (int, slice or sequence; default all).
    region
        Texel region ``x0,y0,w,h`` (see :mod:`formats.regions`); default all.
    components
        Use only the first ``components`` components of each group.
    dtype
        Floating dtype of the reflectance.

    Returns
    -------
    xarray.Dataset
        A ``btf`` dataset (light, view, channel, y, x), linear values.
    """
    from .schemas import btf
    from .store import open_dataset, resolve_group

    group = resolve_group(path, group)
    values = decode_factors(path, group, lights, views, region, components, dtype=dtype)
    src = open_dataset(path, group, decode=False)
    try:
        n_l, n_v = int(src.sizes["light"]), int(src.sizes["view"])
        li, vi = _indices(lights, n_l, "lights"), _indices(views, n_v, "views")
        angles = [
            src[k].values[idx]
            for k, idx in (
                ("light_theta", li),
                ("light_phi", li),
                ("view_theta", vi),
                ("view_phi", vi),
            )
        ]
        model = model_of(dict(src.attrs), path, group)
        channel = model.decoded_names([str(c) for c in src["channel"].values])
        keep = ("sampling", "device", "sample_size_m", "image_origin")
        attrs = {k: src.attrs[k] for k in keep if k in src.attrs}
    finally:
        src.close()
    subset = []
    if lights is not None:
        subset.append(f"lights {li.tolist()}")
    if views is not None:
        subset.append(f"views {vi.tolist()}")
    if region is not None:
        subset.append(f"region {parse_region(region).as_text()}")
    if components is not None:
        subset.append(f"components {int(components)}")
    return btf.from_numpy(
        values,
        *angles,
        channel=channel,
        color_space=_decoded_space(model, len(channel)),
        source_file=f"{os.fspath(path)}:{group}" + (f" ({', '.join(subset)})" if subset else ""),
        reader="cgstore.formats.btf_decode.decoded_btf",
        decoded_from="btf_factors",
        decoded_color_model=json.dumps(model.config()),
        **attrs,
    )

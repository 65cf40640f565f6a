"""Texel-row blocks of any stored BTF (``btf`` or ``btf_factors``), in a requested colour model.

Out-of-core BTF algorithms walk a material in blocks of whole texel rows
``y0:y1``. A ``btf`` holds them as stored values; a ``btf_factors`` store
(what ``cgstore convert`` makes of a Bonn DFMF/FMF file, or ``cgstore btf
compress`` writes) holds ``U S V`` per channel group, and a block is decoded
from the rows of ``U``, the tile of ``V`` and the components it touches
(:func:`formats.btf_decode.decode_factors`), never the whole material.

Values come back range-reduced by ``color_model`` (a
:mod:`formats.color_models` configuration; ``None``: linear values). When a
``btf_factors`` store already holds the requested coding (e.g. a Bonn DFMF in
``yuv_log``, asked for ``yuv_log``) the block is the factor product of the
requested channels only, without decoding to RGB and coding again.

- :func:`stored_btf` says what a group holds (kind, shape, colour model);
- :func:`read_rows` gives (light, view, channel, y1 - y0, nx) blocks of every
  direction (fitting, projection errors);
- :func:`read_pairs` gives (n_s, channel, y1 - y0, nx) blocks of listed
  (light, view) pairs (sparse measurements).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import NumericalError, SchemaError, where

#: Dataset kinds that hold a BTF.
BTF_KINDS = ("btf", "btf_factors")


@dataclass(frozen=True)
class StoredBTF:
    """What a stored BTF group holds.

    Attributes
    ----------
    path, group
        Store file and group.
    kind
        ``"btf"`` or ``"btf_factors"``.
    shape
        (light, view, channel, y, x) of the (decoded) reflectance.
    coding
        Configuration of the colour model the values are stored in
        (``btf_factors``: the factors' model; ``btf``: ``None`` for linear data).
    """

    path: str
    group: str
    kind: str
    shape: tuple[int, int, int, int, int]
    coding: dict[str, Any] | None

    @property
    def full_decode_bytes(self) -> int:
        """Bytes of the whole decoded material as float32 (what a full decode would hold)."""
        return 4 * int(np.prod(self.shape, dtype=np.int64))


def stored_btf(path: str | os.PathLike, group: str | None = None) -> StoredBTF:
    """Describe the BTF in ``path:group`` (``None``: the store's only dataset).

    Raises
    ------
    SchemaError
        The group holds no BTF (the message names what it holds).

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf_factors
    >>> from cgstore.formats.store import write_datasets
    >>> f = btf_factors.from_numpy(np.ones((3, 2, 1)), np.ones((3, 1)), np.ones((3, 1, 4, 5)),
    ...                            [0.0, 0.5], [0, 0], [0.0], [0.0])
    >>> path = os.path.join(tempfile.mkdtemp(), "f.h5")
    >>> _ = write_datasets(path, {"btf/f": f})
    >>> info = stored_btf(path)
    >>> info.kind, info.shape
    ('btf_factors', (2, 1, 3, 4, 5))
    """
    from .btf_decode import model_of
    from .storage import open_store
    from .store import resolve_group

    path = os.fspath(path)
    group = resolve_group(path, group)
    with open_store(path) as f:  # HDF5 or Zarr, path or URL
        g = f[group.strip("/")]
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
        kind = str(attrs.get("cgstore_kind"))
        if kind == "btf":
            shape = tuple(int(s) for s in g["reflectance"].shape)
            space = str(attrs.get("color_space", "linear_rgb"))
            coding = None if space in ("linear_rgb", "spectral") else model_of(attrs).config()
        elif kind == "btf_factors":
            n_l, n_v = g["light_theta"].shape[0], g["view_theta"].shape[0]
            groups, _, ny, nx = g["V"].shape
            cpg = int(np.ravel(attrs["channels_per_group"])[0])
            shape = (int(n_l), int(n_v), int(groups * cpg), int(ny), int(nx))
            coding = model_of(attrs, path, group).config()
        else:
            raise SchemaError(
                f"{where(path, group)}: holds a {kind!r} dataset, not a BTF (expected one of "
                f"{', '.join(BTF_KINDS)})"
            )
    return StoredBTF(path, group, kind, shape, coding)  # type: ignore[arg-type]


def _is_linear(config: dict[str, Any] | None) -> bool:
    return config is None or config.get("name") == "rgb"


def _recode(
    values: np.ndarray, have: dict[str, Any] | None, want: dict[str, Any] | None, axis: int
) -> np.ndarray:
    """Values stored in coding ``have`` as coding ``want`` (``None``: linear)."""
    from .color_models import color_model_from_config

    if _is_linear(have) and _is_linear(want):
        return values
    if have == want:
        return values
    if not _is_linear(have):
        values = color_model_from_config(have).decode(values, axis=axis)
    if not _is_linear(want):
        values = color_model_from_config(want).encode(values, axis=axis)
    return values


def _reflectance(dset: Any, key: tuple) -> np.ndarray:
    """``dset[key]`` as float64 (float16 stored as uint16 bits decoded)."""
    from .store import is_half_bits

    data = dset[key]
    if is_half_bits(dset.dtype, dset.attrs):
        data = data.view(np.float16)
    return np.asarray(data, np.float64)


def _check_finite(values: np.ndarray, info: StoredBTF, y0: int, y1: int) -> None:
    if not np.all(np.isfinite(values)):
        raise NumericalError(
            f"{where(info.path, info.group, 'reflectance')}: texel rows {y0}:{y1} hold NaN or "
            "Inf (after decoding and range reduction)"
        )


def _factor_product(
    g_obj: Any, groups: Sequence[int], rows: np.ndarray, y0: int, y1: int
) -> np.ndarray:
    """(len(groups), rows.size, y1 - y0, nx) float64 ``U[g, rows] S[g] V[g, :, y0:y1]``."""
    from .btf_decode import _read_rows

    U, S, V = g_obj["U"], g_obj["S"], g_obj["V"]
    ranks = np.asarray(g_obj["rank"][...], np.int64)
    nx = V.shape[3]
    out = np.empty((len(groups), rows.size, y1 - y0, nx), np.float64)
    for i, g in enumerate(groups):
        k = int(ranks[g])
        u = _read_rows(U, int(g), rows, k).astype(np.float64)
        u *= np.asarray(S[g, :k], np.float64)
        v = np.asarray(V[g, :k, y0:y1, :], np.float64).reshape(k, -1)
        block = out[i].reshape(rows.size, -1)  # a view: the product is written in place
        np.matmul(u, v, out=block)
        if "mean" in g_obj:
            block += np.asarray(g_obj["mean"][g, :], np.float64)[rows][:, None]
    return out


def _factor_pairs(
    info: StoredBTF, pair_index: np.ndarray, y0: int, y1: int, channels: Sequence[int] | None
) -> np.ndarray:
    """(n, channels, y1 - y0, nx) stored-coding values of direction pairs ``l * n_view + v``."""
    from .storage import open_store

    nc = info.shape[2]
    with open_store(info.path) as f:
        g_obj = f[info.group.strip("/")]
        cpg = int(np.ravel(g_obj.attrs["channels_per_group"])[0])
        wanted = list(range(nc)) if channels is None else [int(c) for c in channels]
        groups = sorted({c // cpg for c in wanted})
        rows = (pair_index[:, None] * cpg + np.arange(cpg)).reshape(-1)
        prod = _factor_product(g_obj, groups, rows, y0, y1)
    prod = prod.reshape(len(groups), pair_index.size, cpg, y1 - y0, -1)
    if len(wanted) == 1:  # one channel (a fit): a view, no copy of the block
        return prod[0, :, wanted[0] % cpg][:, None]
    out = np.empty((pair_index.size, len(wanted)) + prod.shape[3:], np.float64)
    for i, c in enumerate(wanted):
        out[:, i] = prod[groups.index(c // cpg), :, c % cpg]
    return out


def read_rows(
    info: StoredBTF,
    y0: int,
    y1: int,
    *,
    color_model: dict[str, Any] | None = None,
    channels: Sequence[int] | None = None,
) -> np.ndarray:
    """(light, view, channel, y1 - y0, nx) float64 values of texel rows ``y0:y1``.

    Parameters
    ----------
    info
        The stored BTF (:func:`stored_btf`).
    y0, y1
        Texel rows.
    color_model
        Coding of the result (``None``: linear reflectance).
    channels
        Channels *after* coding to return (default all). With a
        ``btf_factors`` store already in that coding only their groups are read.

    Raises
    ------
    NumericalError
        The block holds NaN or Inf.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf_factors
    >>> from cgstore.formats.store import write_datasets
    >>> f = btf_factors.from_numpy(np.ones((3, 2, 1)), np.ones((3, 1)), np.ones((3, 1, 4, 5)),
    ...                            [0.0, 0.5], [0, 0], [0.0], [0.0])
    >>> path = os.path.join(tempfile.mkdtemp(), "f.h5")
    >>> _ = write_datasets(path, {"btf/f": f})
    >>> read_rows(stored_btf(path), 1, 3).shape
    (2, 1, 3, 2, 5)
    """
    nl, nv, nc, _, nx = info.shape
    if info.kind == "btf_factors":
        direct = info.coding == color_model or (_is_linear(info.coding) and _is_linear(color_model))
        pairs = np.arange(nl * nv)
        if direct:
            out = _factor_pairs(info, pairs, y0, y1, channels)
        else:
            out = _recode(_factor_pairs(info, pairs, y0, y1, None), info.coding, color_model, 1)
            if channels is not None:
                out = out[:, list(channels)]
        out = out.reshape(nl, nv, -1, y1 - y0, nx)
    else:
        from .storage import open_store

        with open_store(info.path) as f:
            raw = _reflectance(f[info.group.strip("/")]["reflectance"], np.s_[:, :, :, y0:y1, :])
        out = _recode(raw, info.coding, color_model, 2)
        if channels is not None:
            out = out[:, :, list(channels)]
    _check_finite(out, info, y0, y1)
    return out


def read_pairs(
    info: StoredBTF,
    light: np.ndarray,
    view: np.ndarray,
    y0: int,
    y1: int,
    *,
    color_model: dict[str, Any] | None = None,
) -> np.ndarray:
    """(n_s, channel, y1 - y0, nx) float64 values of the (light[i], view[i]) pairs, rows ``y0:y1``.

    Only those directions are read (``btf``) or decoded (``btf_factors``: the
    ``U`` rows of the pairs and one tile of ``V``).

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats.schemas import btf_factors
    >>> from cgstore.formats.store import write_datasets
    >>> f = btf_factors.from_numpy(np.ones((3, 4, 1)), np.ones((3, 1)), np.ones((3, 1, 4, 5)),
    ...                            [0.0, 0.5], [0, 0], [0.0, 0.2], [0.0, 0.0])
    >>> path = os.path.join(tempfile.mkdtemp(), "f.h5")
    >>> _ = write_datasets(path, {"btf/f": f})
    >>> read_pairs(stored_btf(path), np.array([1, 0]), np.array([0, 1]), 0, 4).shape
    (2, 3, 4, 5)
    """
    light = np.asarray(light, np.int64)
    view = np.asarray(view, np.int64)
    nl, nv, nc, _, nx = info.shape
    if info.kind == "btf_factors":
        direct = info.coding == color_model or (_is_linear(info.coding) and _is_linear(color_model))
        values = _factor_pairs(info, light * nv + view, y0, y1, None)
        out = values if direct else _recode(values, info.coding, color_model, 1)
    else:
        from .storage import open_store

        raw = np.empty((light.size, nc, y1 - y0, nx), np.float64)
        with open_store(info.path) as f:
            dset = f[info.group.strip("/")]["reflectance"]
            for li in np.unique(light):
                idx = np.nonzero(light == li)[0]
                order = np.argsort(view[idx])
                views = view[idx][order].tolist()
                raw[idx[order]] = _reflectance(dset, np.s_[int(li), views, :, y0:y1, :])
        out = _recode(raw, info.coding, color_model, 1)
    _check_finite(out, info, y0, y1)
    return out

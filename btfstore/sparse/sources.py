"""The materials the sparse method reads: any stored BTF, decoded block by block.

Fitting (``fit-basis``), projection errors and reconstruction read a material
as texel-row blocks of its range-reduced BTF matrix. A ``btf`` store is read
with :class:`btfstore.factorize.matrix.BTFMatrix`; a ``btf_factors`` store
(a Bonn DFMF/FMF file after ``cgstore convert``, or ``cgstore btf compress``
output) with :class:`FactorMatrix`, which decodes each block from the
factors (:mod:`formats.factor_blocks`) and so never holds more than a block of
the decoded material: about 72 GB for a 151 x 151 x 512 x 512 material decoded
whole, against one block of rows here.

:func:`scan_materials` lists the materials of the stores given to
``fit-basis``; where a file is not usable its one-line error names the command
that makes it usable.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cgstore.btfstore.factorize.matrix import BTFMatrix
from cgstore.btfstore.synthesis.database import Database, MaterialEntry
from cgstore.formats.errors import ParameterError, where
from cgstore.formats.factor_blocks import BTF_KINDS, StoredBTF, read_rows, stored_btf


@dataclass(frozen=True)
class FactorMatrix:
    """The BTF matrix of a stored ``btf_factors`` material, decoded per block of texel rows.

    The same interface as :class:`~btfstore.factorize.matrix.BTFMatrix` where
    the sparse method uses it (``shape5``, ``shape``, ``read``,
    ``block_ranges``): rows stack ``(light, view, channel)``, columns ``(y, x)``.

    Parameters
    ----------
    path, group
        Store and its ``btf_factors`` group.
    channels
        Coded channels (after ``color_model``) forming the rows; ``None``: all.
    color_model
        Coding of the rows (``None``: linear reflectance). When the factors are
        stored in that coding the block is the factor product of the chosen
        channels only.
    rows_per_block
        Texel rows per block of :meth:`block_ranges`; ``None``: about
        ``max_bytes`` of float64 rows.
    """

    path: str
    group: str
    channels: tuple[int, ...] | None = None
    color_model: dict[str, Any] | None = None
    rows_per_block: int | None = None
    max_bytes: int = 64 * 2**20
    info: StoredBTF | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        info = self.info or stored_btf(os.fspath(self.path), self.group)
        object.__setattr__(self, "path", info.path)
        object.__setattr__(self, "group", info.group)
        object.__setattr__(self, "info", info)
        nc = info.shape[2]
        if self.channels is not None and any(not 0 <= c < nc for c in self.channels):
            raise ParameterError(
                f"{where(info.path, info.group)}: channel indices {list(self.channels)} out of "
                f"range 0..{nc - 1}"
            )

    @property
    def shape5(self) -> tuple[int, int, int, int, int]:
        """(light, view, channel, y, x) of the decoded material (all channels)."""
        assert self.info is not None
        return self.info.shape

    @property
    def n_channels(self) -> int:
        return len(self.channels) if self.channels is not None else self.shape5[2]

    @property
    def shape(self) -> tuple[int, int]:
        nl, nv, _, ny, nx = self.shape5
        return (nl * nv * self.n_channels, ny * nx)

    def block_ranges(self) -> list[tuple[int, int]]:
        """Texel-row ranges ``(y0, y1)`` of the blocks, in order."""
        nl, nv, _, ny, nx = self.shape5
        step = self.rows_per_block or max(
            1, self.max_bytes // max(8 * nl * nv * self.n_channels * nx, 1)
        )
        return [(y0, min(ny, y0 + int(step))) for y0 in range(0, ny, int(step))]

    def read(self, y0: int, y1: int, dtype: Any = np.float64) -> np.ndarray:
        """Rows ``y0:y1`` as an (n, (y1 - y0) * nx) array, decoded from the factors."""
        assert self.info is not None
        block = read_rows(
            self.info,
            y0,
            y1,
            color_model=self.color_model,
            channels=None if self.channels is None else list(self.channels),
        )
        nl, nv, nc, by, nx = block.shape
        return np.asarray(block.reshape(nl * nv * nc, by * nx), dtype)


def material_matrix(
    path: str | os.PathLike,
    group: str,
    *,
    channels: tuple[int, ...] | None = None,
    color_model: dict[str, Any] | None = None,
) -> BTFMatrix | FactorMatrix:
    """The block-readable BTF matrix of any stored BTF (``btf`` or ``btf_factors``).

    Raises
    ------
    ParameterError
        The group holds no BTF (the message says which command makes one).
    """
    info = _stored(path, group, "fit or read")
    if info.kind == "btf_factors":
        return FactorMatrix(info.path, info.group, channels, color_model, info=info)
    return BTFMatrix(info.path, info.group, channels=channels, color_model=color_model)


def _stored(path: str | os.PathLike, group: str | None, what: str) -> StoredBTF:
    from cgstore.formats.errors import SchemaError

    try:
        return stored_btf(os.fspath(path), group)
    except SchemaError as exc:
        raise ParameterError(f"{exc}; nothing to {what} here{_hint(path)}") from None


def _hint(path: str | os.PathLike) -> str:
    """How to make a usable material store of ``path`` (text to append to an error)."""
    from cgstore.formats import store

    path = os.fspath(path)
    if not store.is_hdf5(path):
        return (
            f"; make a store of a Bonn DFMF/FMF/BDI file with `cgstore convert {path} "
            "STORE.h5`, of another format with `cgstore convert --from FORMAT`"
        )
    kinds = {i.kind for i in store.list_datasets(path)}
    if "btf_basis" in kinds:
        return (
            "; it holds a basis (btf_basis), not a material: bases go to `cgstore btf plan` "
            "and to reconstruct's BASIS and PLAN, materials to `fit-basis` and to "
            "reconstruct's MEASUREMENT"
        )
    return "; make one with `cgstore convert` (Bonn files) or `cgstore btf generate`"


def btf_group(path: str | os.PathLike, group: str | None, what: str = "measure") -> str:
    """The BTF group of a store to ``what`` (``None``: its only ``btf``/``btf_factors``).

    Raises
    ------
    ParameterError
        Not a store, no BTF in it, several and no ``group``, or ``group`` not
        a BTF; the message names the command that makes the input usable.
    """
    from cgstore.formats import store

    path = os.fspath(path)
    if not store.is_hdf5(path):
        raise ParameterError(f"{path}: not a cgstore store{_hint(path)}")
    if group is not None:
        return _stored(path, group, what).group
    found = [i.group for i in store.list_datasets(path) if i.kind in BTF_KINDS]
    if not found:
        raise ParameterError(f"{path}: holds no btf or btf_factors dataset to {what}{_hint(path)}")
    if len(found) > 1:
        raise ParameterError(
            f"{path}: holds {len(found)} BTFs ({', '.join(found)}); choose one with the group "
            "option (--measurement-group)"
        )
    return found[0]


def scan_materials(
    paths: Sequence[str | os.PathLike], *, cluster: str | None = None, unlabelled: bool = False
) -> Database:
    """Every stored BTF (``btf`` and ``btf_factors``) of the given stores, with its class.

    Parameters
    ----------
    paths
        Store files.
    cluster
        The class being fitted (named in the error for unlabelled materials).
    unlabelled
        Materials without a ``material_class`` attribute belong to ``cluster``.

    Raises
    ------
    ParameterError
        A file is not a store or holds no BTF (the message names the command
        that makes it usable), or a material has no class and ``unlabelled``
        is off.
    """
    from cgstore.formats import storage, store

    entries = []
    for path in paths:
        path = os.fspath(path)
        if not (storage.is_zarr(path) or store.is_hdf5(path)):
            raise ParameterError(f"{path}: not a cgstore store{_hint(path)}")
        infos = [i for i in store.list_datasets(path) if i.kind in BTF_KINDS]
        if not infos:
            raise ParameterError(f"{path}: holds no btf or btf_factors dataset to fit{_hint(path)}")
        with storage.open_store(path) as f:  # HDF5 or Zarr
            labels = [f[i.group.strip("/")].attrs.get("material_class") for i in infos]
        for info, label in zip(infos, labels, strict=True):
            group = "/" + info.group.strip("/")
            label = label.decode() if isinstance(label, bytes) else label
            if label is None and unlabelled and cluster is not None:
                label = cluster
            if label is None:
                raise ParameterError(
                    f"{where(path, group)}: no class label (no 'material_class' attribute); "
                    f"add --unlabelled to fit it as a member of --cluster {cluster or 'NAME'}"
                )
            entries.append(MaterialEntry(path, group, str(label)))
    return Database(entries)

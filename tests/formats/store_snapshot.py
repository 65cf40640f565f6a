"""Byte-level snapshots of a store's groups, read with plain h5py (the independent reference).

A snapshot holds, per HDF5 object below a group, its kind, attributes (object
references resolved to object names), dtype, shape, chunking, filters, values
and, for chunked datasets, the stored bytes of every chunk as HDF5 returns
them (``read_direct_chunk``: the compressed bytes, not decoded values; for
variable-length strings, whose chunks hold heap addresses, the values only).
"""

from __future__ import annotations

import h5py
import numpy as np

HIDDEN = ".cgstore-tmp-"


def _ref_name(f: h5py.File, ref) -> str:
    return f[ref].name if ref else ""


def _attr(f: h5py.File, key: str, value) -> object:
    if key == "DIMENSION_LIST":
        return [[_ref_name(f, r) for r in refs] for refs in value]
    if key == "REFERENCE_LIST":
        return sorted((_ref_name(f, row[0]), int(row[1])) for row in value)
    arr = np.asarray(value)
    return (str(arr.dtype), arr.tolist())


def _chunks(dset: h5py.Dataset) -> list[tuple[tuple[int, ...], int, bytes]]:
    # variable-length strings: chunks hold global-heap addresses, not text (values compared)
    if dset.chunks is None or dset.dtype.kind == "O":
        return []
    out = []
    for i in range(dset.id.get_num_chunks()):
        info = dset.id.get_chunk_info(i)
        mask, raw = dset.id.read_direct_chunk(info.chunk_offset)
        out.append((tuple(info.chunk_offset), int(mask), bytes(raw)))
    return out


def snapshot(path, groups: list[str] | None = None) -> dict[str, tuple]:
    """``{object path: description}`` of every object below ``groups`` (default: all visible)."""
    out: dict[str, tuple] = {}
    with h5py.File(path, "r") as f:
        roots = groups if groups is not None else ["/"]
        for root in roots:
            if root not in f:
                continue

            def visit(name, obj, root=root):
                full = f"{root.rstrip('/')}/{name}"
                if HIDDEN in full:
                    return
                attrs = {k: _attr(f, k, v) for k, v in obj.attrs.items()}
                if isinstance(obj, h5py.Dataset):
                    values = obj[()]
                    data = values.tolist() if values.dtype.kind == "O" else values.tobytes()
                    out[full] = (
                        "dataset",
                        attrs,
                        str(obj.dtype),
                        obj.shape,
                        obj.chunks,
                        obj.compression,
                        obj.shuffle,
                        data,
                        _chunks(obj),
                    )
                else:
                    out[full] = ("group", attrs)

            visit("", f[root])
            f[root].visititems(visit)
    return out


def without(snap: dict[str, tuple], groups: list[str]) -> dict[str, tuple]:
    """``snap`` less every object at or below one of ``groups``."""
    prefixes = [g.rstrip("/") for g in groups]
    return {
        k: v for k, v in snap.items() if not any(k == p or k.startswith(p + "/") for p in prefixes)
    }


def root_members(path) -> list[str]:
    with h5py.File(path, "r") as f:
        return sorted(f)

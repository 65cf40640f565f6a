"""What ``cgstore inspect`` and ``cgstore validate`` report about a store.

The report is plain data (JSON-able): the group tree with kind and version,
per variable its dims, shape, dtype, chunks, compression and ratio, the
schema's units and description, attributes, schema problems, and optionally
statistics computed out of core.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CgstoreError, SchemaError


def _jsonable(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def _compression(dset: Any) -> str:
    metadata = getattr(dset, "metadata", None)
    if metadata is not None and hasattr(metadata, "codecs"):  # a zarr v3 array
        return _zarr_compression(metadata.codecs)
    if dset.compression is None:
        text = "none"
    elif dset.compression == "gzip":
        text = f"gzip:{dset.compression_opts}"
    else:
        text = str(dset.compression)
    return text + ("+shuffle" if dset.shuffle else "")


def _zarr_compression(codecs: Any) -> str:
    """``blosc:zlib:4+shuffle``, ``gzip:4`` or ``none``: a zarr array's compressors, short."""
    parts = []
    for codec in codecs:
        name = type(codec).__name__.removesuffix("Codec").lower()
        if name in ("bytes", "vlenutf8", "vlenbytes"):
            continue
        if name == "blosc":
            text = f"blosc:{codec.cname.value}:{codec.clevel}"
            parts.append(text + ("+shuffle" if codec.shuffle.value != "noshuffle" else ""))
        elif hasattr(codec, "level"):
            parts.append(f"{name}:{codec.level}")
        else:
            parts.append(name)
    return "+".join(parts) or "none"


def _members(root: Any, group: str) -> list[Any]:
    """The members of ``group`` of an open h5py file or zarr group."""
    g = root[group.strip("/")]
    return [g[k] for k in g.keys()]


def _stored_bytes(dset: Any) -> int:
    if hasattr(dset, "nbytes_stored"):
        return int(dset.nbytes_stored())
    return int(dset.id.get_storage_size())


def _check_zarr_arrays(path: Any) -> None:
    """A Zarr store's arrays all decodable here (an unknown codec named), before listing them."""
    from .storage import is_zarr

    if is_zarr(path):
        from .zarr_read import check_arrays, node_documents

        check_arrays(path, node_documents(path))


def _store_size(path: Any) -> int:
    from .storage import is_zarr

    if is_zarr(path):
        from .zarr_read import list_keys

        return sum(list_keys(path).values())
    return Path(path).stat().st_size


def _open_group(path: Any, group: str) -> Any:
    """``group`` as stored (undecoded, unvalidated): h5netcdf for HDF5, zarr for Zarr."""
    import xarray as xr

    from .storage import is_zarr

    if is_zarr(path):
        from .zarr_read import open_dataset

        return open_dataset(path, group)
    return xr.open_dataset(
        path, group=group, engine="h5netcdf", decode_times=False, decode_timedelta=False
    )


def variable_stats(
    path: str | os.PathLike, group: str, name: str, *, progress: Any = None
) -> dict[str, Any]:
    """Min, max, mean and NaN count of a stored numeric variable, block by block (float64)."""
    from .blocks import iter_blocks, variable_info

    info = variable_info(path, group, name)
    if not info["shape"] or np.dtype(info["dtype"]).kind not in "iufb":
        return {}
    lo, hi, total, count, nans = np.inf, -np.inf, 0.0, 0, 0
    if int(np.prod(info["shape"])) == 0:
        return {"min": None, "max": None, "mean": None, "nan_count": 0, "count": 0}
    for block in iter_blocks(path, group, name, info["dims"][0]):
        data = np.asarray(block.data, dtype=np.float64)
        finite = data[~np.isnan(data)]
        nans += int(data.size - finite.size)
        if finite.size:
            lo = min(lo, float(finite.min()))
            hi = max(hi, float(finite.max()))
            total += float(finite.sum())
            count += int(finite.size)
        if progress is not None:
            progress.update(block.data.nbytes)
    mean = total / count if count else None
    return {
        "min": lo if count else None,
        "max": hi if count else None,
        "mean": mean,
        "nan_count": nans,
        "count": count,
    }


def describe_store(
    path: str | os.PathLike,
    group: str | None = None,
    *,
    stats: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Describe every dataset of ``path`` (or one ``group``) as a JSON-able dict.

    Parameters
    ----------
    path
        Store file.
    group
        Restrict to one dataset group.
    stats
        Also compute min/max/mean/NaN count of numeric variables (reads all data,
        block by block).
    progress
        Show a progress bar for the statistics.

    Returns
    -------
    dict
        ``{"file", "size_bytes", "attrs", "groups": [...], "valid"}``; each group
        has ``path``, ``kind``, ``version``, ``description``, ``dims``,
        ``attrs``, ``variables`` and ``problems``.
    """
    from .progress import progress_bar
    from .schemas import check, get_schema
    from .storage import is_url, open_store
    from .store import list_datasets, resolve_group

    path = path if is_url(path) else Path(path)
    infos = list_datasets(path)
    if group is not None:
        wanted = resolve_group(path, group)
        infos = [i for i in infos if i.group == wanted]
    report: dict[str, Any] = {"file": str(path), "size_bytes": _store_size(path), "groups": []}
    _check_zarr_arrays(path)
    with open_store(path) as f:
        report["attrs"] = {k: _jsonable(v) for k, v in f.attrs.items() if not k.startswith("_")}
        total_bytes = sum(
            d.nbytes for i in infos for d in _members(f, i.group) if hasattr(d, "dtype")
        )
        bar_ctx = progress_bar(total_bytes, "stats", enabled=progress and stats, unit="B")
        with bar_ctx as bar:
            for info in infos:
                entry: dict[str, Any] = {
                    "path": info.group,
                    "kind": info.kind,
                    "version": info.version,
                    "problems": [],
                }
                try:
                    schema = get_schema(info.kind, where=f"{path}:{info.group}")
                except SchemaError as exc:
                    schema = None
                    entry["problems"].append(str(exc))
                entry["description"] = schema.description if schema else ""
                try:
                    ds = _open_group(path, info.group)
                except (OSError, ValueError, CgstoreError) as exc:
                    entry["problems"].append(f"{path}:{info.group}: cannot be read ({exc})")
                    report["groups"].append(entry)
                    continue
                with ds:
                    if schema is not None:
                        entry["problems"] += check(ds, schema, file=path, group=info.group)
                    entry["dims"] = {str(k): int(v) for k, v in ds.sizes.items()}
                    entry["attrs"] = {k: _jsonable(v) for k, v in ds.attrs.items()}
                    entry["variables"] = []
                    h5g = f[info.group.strip("/")]
                    for name in ds.variables:
                        name = str(name)
                        dset = h5g[name]
                        decl = schema.var(name) if schema else None
                        nbytes = int(dset.size * dset.dtype.itemsize)
                        stored = _stored_bytes(dset)
                        var: dict[str, Any] = {
                            "name": name,
                            "dims": [str(d) for d in ds.variables[name].dims],
                            "shape": list(dset.shape),
                            "dtype": str(ds.variables[name].dtype),
                            "chunks": list(dset.chunks) if dset.chunks else None,
                            "compression": _compression(dset),
                            "stored_bytes": stored,
                            "ratio": round(nbytes / stored, 3) if stored else None,
                            "units": ds.variables[name].attrs.get("units"),
                            "description": decl.description if decl else "",
                            "coordinate": name in ds.coords,
                        }
                        if stats:
                            var["stats"] = variable_stats(path, info.group, name, progress=bar)
                        entry["variables"].append(var)
                report["groups"].append(entry)
    report["valid"] = all(not g["problems"] for g in report["groups"])
    return report


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError


def format_report(report: dict[str, Any]) -> str:
    """Human-readable text of :func:`describe_store`'s report."""
    lines = [
        f"{report['file']} ({_size(report['size_bytes'])}, "
        f"{len(report['groups'])} dataset{'s' * (len(report['groups']) != 1)})"
    ]
    for g in report["groups"]:
        status = "ok" if not g["problems"] else "INVALID"
        lines.append(f"{g['path']}  [{g['kind']} v{g['version']}, {status}]")
        if g.get("dims"):
            lines.append("  dims: " + ", ".join(f"{k}={v}" for k, v in g["dims"].items()))
        for v in g.get("variables", []):
            unit = f" [{v['units']}]" if v.get("units") not in (None, "1") else ""
            chunks = "x".join(map(str, v["chunks"])) if v["chunks"] else "contiguous"
            ratio = f" ratio {v['ratio']}" if v.get("ratio") else ""
            lines.append(
                f"  {'*' if v['coordinate'] else ' '} {v['name']}({', '.join(v['dims'])}) "
                f"{v['dtype']}{unit}  chunks {chunks}  {v['compression']}{ratio}"
            )
            if v.get("stats"):
                s = v["stats"]
                if s.get("count"):
                    lines.append(
                        f"      min {s['min']:.6g}  max {s['max']:.6g}  "
                        f"mean {s['mean']:.6g}  NaN {s['nan_count']}"
                    )
                else:
                    lines.append(f"      no finite values, NaN {s.get('nan_count', 0)}")
        attrs = {
            k: v
            for k, v in g.get("attrs", {}).items()
            if k not in ("cgstore_kind", "cgstore_version")
        }
        for k, v in attrs.items():
            text = str(v)
            lines.append(f"  @{k} = {text if len(text) <= 70 else text[:67] + '...'}")
        for p in g["problems"]:
            lines.append(f"  problem: {p}")
    return "\n".join(lines)


def validate_store(path: str | os.PathLike) -> dict[str, Any]:
    """Schema-check every dataset of ``path``; raise :class:`SchemaError` if any fails.

    Returns the report of :func:`describe_store` when every group is valid.
    """
    report = describe_store(path)
    if not report["groups"]:
        raise CgstoreError(f"{path}: holds no cgstore dataset")
    from .schemas import summarize

    problems = [p for g in report["groups"] for p in g["problems"]]
    from .storage import is_zarr

    if is_zarr(path):  # zarr reads a missing chunk as fill values: look for every one
        from .zarr_read import missing_chunks

        problems += missing_chunks(path)
    if problems:
        raise SchemaError(summarize(problems))
    return report

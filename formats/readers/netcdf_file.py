"""Generic netCDF / HDF5 files whose variables map onto a cgstore schema.

A group (or the root) becomes a dataset when it has a ``cgstore_kind``
attribute, or when ``kind=`` is given, or when its variables contain every
required variable of exactly one schema. Missing ``cgstore_kind`` /
``cgstore_version`` attributes are filled in, and the result is validated like
any other dataset.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import FormatError, SchemaError
from ..registry import FileFormat, register
from ..schemas import KIND_ATTR, SCHEMAS, VERSION_ATTR, get_schema, validate

NETCDF3_MAGIC = (b"CDF\x01", b"CDF\x02", b"CDF\x05")
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def _candidate_kinds(ds: Any) -> list[str]:
    names = set(map(str, ds.variables))
    return [
        kind
        for kind, schema in SCHEMAS.items()
        if any(v.required for v in schema.variables)
        and all(v.name in names for v in schema.variables if v.required)
    ]


def _groups(path: Path) -> list[str]:
    if not open(path, "rb").read(8).startswith(HDF5_MAGIC):
        return ["/"]
    import h5py

    from ..boundary import reading
    from ..store import open_h5

    found = ["/"]
    with open_h5(path) as f, reading(path, "reading the HDF5 group tree"):
        f.visititems(lambda n, o: found.append("/" + n) if isinstance(o, h5py.Group) else None)
    return found


def read_netcdf(
    path: Path, *, kind: str | None = None, allow_external: bool | str = False, **_: Any
) -> dict[str, Any]:
    """Datasets of a generic netCDF-3/4 or HDF5 file that map onto a schema.

    HDF5 data outside the file is refused unless ``allow_external``
    (see :mod:`formats.h5_safety`).
    """
    import xarray as xr

    from ..h5_safety import check_self_contained

    is_hdf5 = open(path, "rb").read(8).startswith(HDF5_MAGIC)
    if is_hdf5:
        check_self_contained(path, allow_external=allow_external)
    engine = "h5netcdf" if is_hdf5 else "scipy"
    out: dict[str, Any] = {}
    reasons = []
    for group in _groups(path):
        try:
            ds = xr.open_dataset(
                path,
                group=None if group == "/" else group,
                engine=engine,
                decode_times=False,
                decode_timedelta=False,
                chunks={},
            )
        except (OSError, ValueError) as exc:
            raise FormatError(f"{path}:{group}: cannot be read as netCDF ({exc})") from None
        if not ds.variables:
            continue
        chosen = kind or ds.attrs.get(KIND_ATTR)
        if chosen is None:
            kinds = _candidate_kinds(ds)
            if len(kinds) != 1:
                reasons.append(f"{group}: matches {kinds or 'no schema'}")
                continue
            chosen = kinds[0]
        schema = get_schema(chosen, where=f"{path}:{group}")
        ds.attrs.setdefault(KIND_ATTR, schema.kind)
        ds.attrs[KIND_ATTR] = schema.kind
        ds.attrs.setdefault(VERSION_ATTR, schema.version)
        ds.attrs.setdefault("source_file", str(path))
        validate(ds, schema, file=path, group=group)
        out[group if group != "/" else f"/{schema.kind}/{path.stem}"] = ds
    if not out:
        raise SchemaError(
            f"{path}: no group maps onto a cgstore schema ({'; '.join(reasons) or 'empty'}); "
            "pass --option kind=KIND to choose one"
        )
    return out


FORMAT = register(
    FileFormat(
        name="netcdf",
        description="generic netCDF-3/netCDF-4/HDF5 file with variables named as a schema",
        extensions=(".nc", ".nc4", ".h5", ".hdf5", ".cdf"),
        magic=(HDF5_MAGIC, *NETCDF3_MAGIC),
        read=read_netcdf,
        priority=0,
        options=("kind", "allow_external"),
    )
)

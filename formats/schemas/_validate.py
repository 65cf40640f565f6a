"""Check an ``xarray.Dataset`` against the schema of its kind.

The same checks run when a dataset is opened, before it is written and in
``cgstore validate``; they need only metadata and the values of the small
variables that store sizes or indices (``rank``, ``sample_row``: each bounded
by the dimension it counts or indexes), so they are cheap on lazily opened
terabyte datasets.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from ..errors import SchemaError, where
from ._spec import STRING, Schema, Var

if TYPE_CHECKING:
    import xarray as xr

KIND_ATTR = "cgstore_kind"
VERSION_ATTR = "cgstore_version"


def dtype_name(dtype: np.dtype) -> str:
    """Schema spelling of a dtype: ``"str"`` for any string dtype, else numpy's name."""
    dtype = np.dtype(dtype)
    if dtype.kind in "USO":
        return STRING
    return dtype.name


def _attr_type_ok(value: object, type_: str) -> bool:
    if type_ == "str" or type_ == "json":
        if not isinstance(value, str):
            return False
        if type_ == "json":
            try:
                json.loads(value)
            except ValueError:
                return False
        return True
    if type_ == "int":
        return isinstance(value, int | np.integer) and not isinstance(value, bool)
    if type_ == "float":
        return isinstance(value, int | float | np.integer | np.floating)
    if type_ == "floats":
        arr = np.asarray(value)
        return arr.dtype.kind in "iuf"
    raise ValueError(f"unknown attribute type {type_!r} in a schema declaration")


def dataset_version(ds: xr.Dataset, *, file: object = None, group: str | None = None) -> int:
    """The ``cgstore_version`` of ``ds`` as an int, or a :class:`SchemaError`."""
    raw = ds.attrs.get(VERSION_ATTR)
    if raw is None:
        raise SchemaError(f"{where(file, group)}: attribute {VERSION_ATTR!r} is missing")
    try:
        return int(np.asarray(raw).item())
    except (TypeError, ValueError):
        raise SchemaError(
            f"{where(file, group)}: attribute {VERSION_ATTR!r} must be an integer, found {raw!r}"
        ) from None


#: Stored sizes and indices are checked by value up to this many elements (they are small).
BOUNDED_VALUES_MAX = 1 << 20


def bound_problems(values: np.ndarray, var: Var, size: int, vloc: str) -> list[str]:
    """Values of size/index variable ``var`` outside the dimension (of ``size``) they bound.

    ``var.counts_of``: each value in ``1 .. size``; ``var.indexes``: in ``0 .. size - 1``.
    """
    dim = var.counts_of or var.indexes
    values = np.asarray(values)
    if dim is None or values.size == 0 or values.dtype.kind not in "iu":
        return []  # a wrong dtype is reported by the dtype check
    low, high = (1, size) if var.counts_of else (0, size - 1)
    bad = (values < low) | (values > high)
    if not bad.any():
        return []
    first = int(values[bad].flat[0])
    what = "count" if var.counts_of else "index"
    return [
        f"{vloc}: {int(bad.sum())} values are outside {low}..{high} (each is a {what} of "
        f"dimension {dim!r} of size {size}), e.g. {first}"
    ]


def _bound_problems(ds: xr.Dataset, obj: xr.DataArray, var: Var, vloc: str) -> list[str]:
    dim = var.counts_of or var.indexes
    if dim is None or obj.size > BOUNDED_VALUES_MAX:
        return []
    return bound_problems(obj.values, var, int(ds.sizes.get(dim, 0)), vloc)


def check(
    ds: xr.Dataset, schema: Schema, *, file: object = None, group: str | None = None
) -> list[str]:
    """List every way ``ds`` violates ``schema`` (empty when it conforms).

    Each entry is a full sentence naming the file, group and variable.
    """
    problems: list[str] = []
    loc = where(file, group)

    kind = ds.attrs.get(KIND_ATTR)
    if kind != schema.kind:
        problems.append(f"{loc}: {KIND_ATTR} is {kind!r}, expected {schema.kind!r}")
    try:
        version = dataset_version(ds, file=file, group=group)
    except SchemaError as exc:
        problems.append(str(exc))
    else:
        if version > schema.version:
            problems.append(
                f"{loc}: {VERSION_ATTR} is {version}, newer than the {schema.kind!r} schema "
                f"version {schema.version} this cgstore knows; upgrade cgstore to read it"
            )
        elif version < 1:
            problems.append(f"{loc}: {VERSION_ATTR} is {version}, expected >= 1")

    for attr in schema.attrs:
        if attr.name not in ds.attrs:
            if attr.required:
                problems.append(f"{loc}: required attribute {attr.name!r} is missing")
            continue
        if not _attr_type_ok(ds.attrs[attr.name], attr.type):
            problems.append(
                f"{loc}: attribute {attr.name!r} should be of type {attr.type}, "
                f"found {ds.attrs[attr.name]!r}"
            )
        elif attr.choices and ds.attrs[attr.name] not in attr.choices:
            problems.append(
                f"{loc}: attribute {attr.name!r} is {ds.attrs[attr.name]!r}, expected one of "
                f"{', '.join(attr.choices)}"
            )

    for dim, size in ds.sizes.items():
        decl = schema.dim(str(dim))
        if decl is None:
            known = ", ".join(d.name for d in schema.dims)
            problems.append(
                f"{loc}: dimension {dim!r} is not part of the {schema.kind!r} schema "
                f"(known: {known})"
            )
        else:
            if decl.size is not None and size != decl.size:
                problems.append(f"{loc}: dimension {dim!r} has size {size}, expected {decl.size}")
            if decl.coord_units is not None:
                coord = ds.variables.get(dim)
                if coord is None:
                    problems.append(
                        f"{where(file, group, str(dim))}: dimension {dim!r} needs a coordinate "
                        f"variable of the same name (units {decl.coord_units!r})"
                    )
                elif str(coord.attrs.get("units")) != decl.coord_units:
                    problems.append(
                        f"{where(file, group, str(dim))}: expected units {decl.coord_units!r}, "
                        f"found {coord.attrs.get('units')!r}"
                    )

    present = set(map(str, ds.variables))
    for var in schema.variables:
        if var.name not in present:
            if var.required:
                problems.append(f"{where(file, group, var.name)}: required variable is missing")
            continue
        obj = ds[var.name]
        vloc = where(file, group, var.name)
        if tuple(map(str, obj.dims)) != var.dims:
            problems.append(
                f"{vloc}: expected dims ({', '.join(var.dims)}), "
                f"found ({', '.join(map(str, obj.dims))})"
            )
        found = dtype_name(obj.dtype)
        if found not in var.dtypes:
            problems.append(f"{vloc}: expected dtype {' or '.join(var.dtypes)}, found {found}")
        units = obj.attrs.get("units")
        if var.units is not None and units is not None and str(units) != var.units:
            problems.append(f"{vloc}: expected units {var.units!r}, found {units!r}")
        problems.extend(_bound_problems(ds, obj, var, vloc))

    declared = {v.name for v in schema.variables}
    extras = sorted(present - declared - {str(d) for d in ds.dims})
    if extras and not schema.extra_variables:
        problems.append(f"{loc}: variables {extras} are not part of the {schema.kind!r} schema")
    if schema.require_one_of and not present & set(schema.require_one_of):
        problems.append(
            f"{loc}: a {schema.kind!r} dataset needs at least one of "
            f"{', '.join(schema.require_one_of)}"
        )
    return problems


def summarize(problems: list[str]) -> str:
    """One line for a list of problems: the first, then the rest after it."""
    if len(problems) == 1:
        return problems[0]
    return f"{problems[0]} (and {len(problems) - 1} more problems: " + "; ".join(problems[1:]) + ")"


def validate(
    ds: xr.Dataset, schema: Schema, *, file: object = None, group: str | None = None
) -> None:
    """Raise :class:`SchemaError` listing every violation of ``schema`` by ``ds``."""
    problems = check(ds, schema, file=file, group=group)
    if problems:
        raise SchemaError(summarize(problems))

"""The validated funnel every constructor (and so every reader) ends in."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import SchemaError
from ._spec import STRING, Schema
from ._validate import KIND_ATTR, VERSION_ATTR, validate

if TYPE_CHECKING:
    import xarray as xr


def _as_attr(value: Any) -> Any:
    """Turn a Python value into something netCDF can store as an attribute."""
    if isinstance(value, dict | list | tuple) and not (
        isinstance(value, list | tuple) and value and all(isinstance(v, int | float) for v in value)
    ):
        return json.dumps(value)
    if isinstance(value, bool | np.bool_):
        return int(value)
    return value


def build_dataset(
    schema: Schema,
    variables: Mapping[str, Any],
    attrs: Mapping[str, Any] | None = None,
    *,
    extra_dims: Mapping[str, tuple[str, ...]] | None = None,
) -> xr.Dataset:
    """Assemble and validate an ``xarray.Dataset`` of ``schema``'s kind.

    Parameters
    ----------
    schema
        The kind's declaration.
    variables
        Name -> array. Declared variables take their dims, dtype and units from
        the schema; undeclared ones (where the schema allows them) must be
        given as ``(dims, array)`` or ``(dims, array, attrs)`` tuples.
        ``None`` values are skipped, so optional variables can be passed
        unconditionally.
    attrs
        Dataset attributes; dicts and lists are stored as JSON strings.
    extra_dims
        Dims of declared variables that differ from the declaration (unused
        by the built-in kinds; kept for pattern dims).

    Returns
    -------
    xarray.Dataset
        Validated, with ``cgstore_kind`` and ``cgstore_version`` set.
    """
    import xarray as xr

    data_vars: dict[str, Any] = {}
    coords: dict[str, Any] = {}
    for name, value in variables.items():
        if value is None:
            continue
        decl = schema.var(name)
        if decl is None:
            if not (isinstance(value, tuple) and len(value) in (2, 3)):
                raise SchemaError(
                    f"variable {name!r} is not declared by the {schema.kind!r} schema; "
                    "pass it as (dims, array[, attrs])"
                )
            dims, arr, *rest = value
            vattrs = dict(rest[0]) if rest else {}
            data_vars[name] = xr.Variable(tuple(dims), np.asarray(arr), vattrs)
            continue
        dims = (extra_dims or {}).get(name, decl.dims)
        if isinstance(value, xr.DataArray | xr.Variable):
            arr = value.data
            vattrs = dict(value.attrs)
        else:
            arr = value
            vattrs = {}
        canonical = decl.dtypes[0]
        if canonical == STRING:
            arr = np.asarray(arr, dtype=object).astype(str)
        else:
            current = getattr(arr, "dtype", None)
            allowed = {np.dtype(d) for d in decl.dtypes if d != STRING}
            if current is None or np.dtype(current) not in allowed:
                arr = (
                    arr.astype(canonical)
                    if hasattr(arr, "astype")
                    else np.asarray(arr, dtype=canonical)
                )
        if np.ndim(arr) != len(dims):
            raise SchemaError(
                f"variable {name!r} of a {schema.kind!r} dataset: expected "
                f"{len(dims)} dims ({', '.join(dims)}), got an array of shape {np.shape(arr)}"
            )
        if decl.units is not None:
            vattrs.setdefault("units", decl.units)
        if decl.description:
            vattrs.setdefault("long_name", decl.description)
        target = coords if decl.coord else data_vars
        target[name] = xr.Variable(dims, arr, vattrs)
    all_attrs = {KIND_ATTR: schema.kind, VERSION_ATTR: schema.version}
    all_attrs.update({k: _as_attr(v) for k, v in (attrs or {}).items() if v is not None})
    try:
        ds = xr.Dataset(data_vars, coords=coords, attrs=all_attrs)
    except ValueError as exc:  # conflicting sizes
        raise SchemaError(f"cannot assemble a {schema.kind!r} dataset: {exc}") from None
    validate(ds, schema)
    return ds

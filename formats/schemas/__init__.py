"""Schema declarations, one module per kind of dataset.

>>> from cgstore.formats.schemas import get_schema
>>> get_schema("btf").variables[0].dims
('light', 'view', 'channel', 'y', 'x')
"""

from __future__ import annotations

from ..errors import SchemaError
from . import btf, btf_basis, btf_factors, descriptors, gaze, particles
from ._spec import STRING, Attr, Dim, Schema, Var
from ._validate import (
    KIND_ATTR,
    VERSION_ATTR,
    check,
    dataset_version,
    dtype_name,
    summarize,
    validate,
)

#: Every kind, by its ``cgstore_kind`` value.
SCHEMAS: dict[str, Schema] = {
    m.SCHEMA.kind: m.SCHEMA for m in (btf, btf_factors, btf_basis, particles, gaze, descriptors)
}


def get_schema(kind: object, *, where: str = "") -> Schema:
    """The schema of ``kind``, or a :class:`SchemaError` listing the known kinds."""
    try:
        return SCHEMAS[str(kind)]
    except KeyError:
        prefix = f"{where}: " if where else ""
        raise SchemaError(
            f"{prefix}unknown {KIND_ATTR} {kind!r}; expected one of {', '.join(SCHEMAS)}"
        ) from None


def schema_of(ds: object, *, file: object = None, group: str | None = None) -> Schema:
    """The schema named by a dataset's ``cgstore_kind`` attribute."""
    from ..errors import where as _where

    kind = getattr(ds, "attrs", {}).get(KIND_ATTR)
    if kind is None:
        raise SchemaError(f"{_where(file, group)}: attribute {KIND_ATTR!r} is missing")
    return get_schema(kind, where=_where(file, group))


__all__ = [
    "SCHEMAS",
    "STRING",
    "KIND_ATTR",
    "VERSION_ATTR",
    "Attr",
    "Dim",
    "Schema",
    "Var",
    "check",
    "dataset_version",
    "dtype_name",
    "get_schema",
    "schema_of",
    "summarize",
    "validate",
]

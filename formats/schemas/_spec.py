"""Types in which the schemas are declared: plain frozen data, no behaviour.

A :class:`Schema` lists the dimensions, variables and attributes of one kind of
dataset. Validation (:mod:`formats.schemas._validate`), ``cgstore inspect``
and the documentation are all generated from these declarations.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

#: dtype names accepted for string variables (numpy ``U``/``O`` arrays).
STRING = "str"


@dataclass(frozen=True)
class Dim:
    """A dimension of a schema.

    Parameters
    ----------
    name
        Dimension name, or a regular expression when ``pattern`` is true
        (e.g. ``time_[a-z0-9]+`` for the per-stream clocks of a gaze trial).
    size
        Required size, or ``None`` for any size.
    unlimited
        Stored as an unlimited (appendable) netCDF dimension.
    description
        What one index along this dimension is.
    pattern
        ``name`` is a regular expression matched against whole names.
    coord_units
        When set, every dimension of this name must have a coordinate variable
        of the same name with these units (e.g. each gaze clock in ``s``).
    """

    name: str
    size: int | None = None
    unlimited: bool = False
    description: str = ""
    pattern: bool = False
    coord_units: str | None = None

    def matches(self, name: str) -> bool:
        if self.pattern:
            return re.fullmatch(self.name, name) is not None
        return self.name == name


@dataclass(frozen=True)
class Var:
    """A variable (or coordinate) of a schema.

    Parameters
    ----------
    name
        Variable name.
    dims
        Dimension names, in storage order.
    dtypes
        Accepted dtype names; the first one is what constructors produce.
        ``"str"`` means a string variable.
    units
        Units attribute written with the variable (UDUNITS spelling), or
        ``None`` for dimensionless/none.
    description
        One line, shown by ``cgstore inspect`` and the docs.
    required
        Whether every dataset of the kind must have it.
    coord
        Stored as a coordinate (shown by xarray under ``coords``).
    counts_of
        The values count elements of this dimension: each must lie in
        ``1 .. size(dim)`` (e.g. ``rank`` counts ``component``s).
    indexes
        The values index this dimension: each must lie in ``0 .. size(dim) - 1``.
    """

    name: str
    dims: tuple[str, ...]
    dtypes: tuple[str, ...] = ("float32",)
    units: str | None = None
    description: str = ""
    required: bool = True
    coord: bool = False
    counts_of: str | None = None
    indexes: str | None = None


@dataclass(frozen=True)
class Attr:
    """A dataset attribute of a schema.

    ``type`` is one of ``"str"``, ``"int"``, ``"float"``, ``"json"`` (a JSON
    document stored as a string) or ``"floats"`` (a 1-D numeric array).
    """

    name: str
    type: str = "str"
    required: bool = True
    description: str = ""
    units: str | None = None
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Schema:
    """The declaration of one kind of dataset.

    Parameters
    ----------
    kind
        Value of the ``cgstore_kind`` attribute.
    version
        Current schema version (``cgstore_version``). Readers refuse files
        whose version is newer.
    description
        One paragraph for docs and ``inspect``.
    dims, variables, attrs
        The declarations.
    chunks
        Default chunk length per dimension; clipped to the actual size.
        Dimensions not listed are stored whole in one chunk.
    extra_variables
        Whether variables not declared are allowed (their dimensions must
        still be declared ones).
    require_one_of
        At least one of these variables must be present (for kinds whose
        variables are all optional, e.g. descriptor indexes).
    """

    kind: str
    version: int
    description: str
    dims: tuple[Dim, ...]
    variables: tuple[Var, ...]
    attrs: tuple[Attr, ...] = ()
    chunks: dict[str, int] = field(default_factory=dict)
    extra_variables: bool = False
    require_one_of: tuple[str, ...] = ()

    def dim(self, name: str) -> Dim | None:
        """The declaration matching dimension ``name``, or ``None``."""
        for d in self.dims:
            if d.matches(name):
                return d
        return None

    def var(self, name: str) -> Var | None:
        """The declaration of variable ``name``, or ``None``."""
        for v in self.variables:
            if v.name == name:
                return v
        return None

    def chunk_length(self, dim: str) -> int | None:
        """Default chunk length along ``dim`` (``None``: whole dimension)."""
        if dim in self.chunks:
            return self.chunks[dim]
        decl = self.dim(dim)
        if decl is not None and decl.pattern and decl.name in self.chunks:
            return self.chunks[decl.name]
        return None

"""Documentation of the schemas, generated from their declarations (never written twice)."""

from __future__ import annotations

from ._spec import Schema


def schema_markdown(schema: Schema) -> str:
    """A markdown page for one schema: dimensions, variables, attributes, default chunks.

    Examples
    --------
    >>> from cgstore.formats.schemas import get_schema
    >>> print(schema_markdown(get_schema("gaze")).splitlines()[0])
    ## `gaze` (version 1)
    """
    lines = [f"## `{schema.kind}` (version {schema.version})", "", schema.description, ""]
    lines += ["| dimension | size | notes |", "|---|---|---|"]
    for d in schema.dims:
        notes = [d.description]
        if d.unlimited:
            notes.append("unlimited (appendable)")
        if d.pattern:
            notes.append("name pattern")
        if d.coord_units:
            notes.append(f"coordinate of the same name in {d.coord_units}")
        if d.name in schema.chunks:
            notes.append(f"default chunk {schema.chunks[d.name]}")
        lines.append(f"| `{d.name}` | {d.size or 'any'} | {'; '.join(filter(None, notes))} |")
    lines += [
        "",
        "| variable | dims | dtype | units | required | description |",
        "|---|---|---|---|---|---|",
    ]
    for v in schema.variables:
        lines.append(
            f"| `{v.name}`{' (coord)' if v.coord else ''} | ({', '.join(v.dims)}) | "
            f"{' or '.join(v.dtypes)} | {v.units or ''} | {'yes' if v.required else 'no'} | "
            f"{v.description} |"
        )
    if schema.attrs:
        lines += ["", "| attribute | type | required | description |", "|---|---|---|---|"]
        for a in schema.attrs:
            desc = a.description + (f" (one of {', '.join(a.choices)})" if a.choices else "")
            unit = f" [{a.units}]" if a.units else ""
            lines.append(
                f"| `{a.name}` | {a.type}{unit} | {'yes' if a.required else 'no'} | {desc} |"
            )
    notes = []
    if schema.extra_variables:
        notes.append("Further variables are allowed when their dimensions are declared ones.")
    if schema.require_one_of:
        notes.append(f"At least one of {', '.join(schema.require_one_of)} must be present.")
    if notes:
        lines += [""] + notes
    return "\n".join(lines) + "\n"

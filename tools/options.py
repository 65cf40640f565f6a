"""Click options shared by several commands, so each means one thing everywhere."""

from __future__ import annotations

import click

#: The one meaning of ``--force`` (library: ``store.write_dataset(if_exists="replace_group")``).
FORCE_HELP = (
    "Replace the dataset groups this command writes; other groups of the store are kept. "
    "Outputs that are not stores (PNG, VTK, CSV, ...) are overwritten."
)

#: ``--force`` for every command that writes (see :data:`FORCE_HELP`).
force_option = click.option("--force", is_flag=True, help=FORCE_HELP)

#: ``--json`` for every command that reports something: one JSON document on stdout.
json_option = click.option(
    "--json", "as_json", is_flag=True, help="Print the result as JSON (for scripts)."
)

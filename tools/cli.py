"""The ``cgstore`` command line.

Each command lives in its own module ``tools/<name>_cmd.py`` exposing a click
command (or group) called ``command``; the root group finds them without
importing anything heavy, so ``cgstore --help`` starts fast. Every command is
also a library call: modules here only parse arguments, show progress and print.

Exit codes: 0 success, 1 user error (one line on stderr, no traceback unless
``--debug``), 2 usage error.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from collections.abc import Sequence

import click

from cgstore import tools


class _CommandFinder(click.Group):
    """Root group that loads ``tools/*_cmd.py`` modules on demand."""

    def _modules(self) -> dict[str, str]:
        found = {}
        for info in pkgutil.iter_modules(tools.__path__):
            if info.name.endswith("_cmd"):
                found[info.name[: -len("_cmd")].replace("_", "-")] = f"cgstore.tools.{info.name}"
        return found

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(self._modules()) | set(self.commands))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        module = self._modules().get(cmd_name)
        if module is None:
            return None
        return importlib.import_module(module).command


@click.group(cls=_CommandFinder, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
@click.version_option(package_name="cgstore")
def cli(debug: bool) -> None:
    """cgstore: computer-graphics research data in chunked netCDF-4/HDF5.

    Stores BTFs, particle trajectories, gaze curves and descriptor indexes in
    files that open with h5py, netCDF tools and xarray, and runs out-of-core
    algorithms on them.
    """


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (the console script exits with it)."""
    from cgstore.formats.errors import CgstoreError

    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
        cli.main(args=args, prog_name="cgstore", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.ClickException as exc:
        if debug:
            raise
        exc.show()
        return 2 if isinstance(exc, click.UsageError) else 1
    except click.exceptions.Abort:
        click.echo("cgstore: aborted", err=True)
        return 1
    except CgstoreError as exc:
        if debug:
            raise
        click.echo(f"cgstore: error: {exc}", err=True)
        return 1
    except ModuleNotFoundError as exc:
        from cgstore.formats.extras import COMMAND_EXTRAS, install_hint

        hint = install_hint(exc.name or "", COMMAND_EXTRAS.get(args[0] if args else ""))
        if debug or hint is None:
            raise
        command = " ".join(a for a in args[:2] if not a.startswith("-"))
        click.echo(f"cgstore: error: cgstore {command} {hint}", err=True)
        return 1
    except KeyboardInterrupt:
        click.echo("cgstore: interrupted", err=True)
        return 130
    return 0


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    run()

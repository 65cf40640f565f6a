"""Packaging: what the code imports is declared, extras install the science stacks, and the
core install runs ``cgstore demo`` without any of them."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

from cgstore.formats.extras import PROVIDERS, install_hint

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("cgstore", "formats", "btfstore", "sims", "retrieval", "tools")
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
#: Import names whose distribution is spelt differently (the rest: the same, lower case).
DISTRIBUTION_OF = {
    "cv2": "opencv-python-headless",
    "OpenEXR": "openexr",
    "vtkmodules": "vtk",
    "PIL": "pillow",
}
#: Modules that arrive with a declared distribution (dask[array] brings toolz, ...).
INDIRECT = {"toolz", "tlz", "llvmlite"}
#: What the core install leaves out (must not be needed by the store, the engine or demo).
NOT_CORE = sorted(set(PROVIDERS) | {"pyvista", "netCDF4"})


def _name(requirement: str) -> str:
    return re.split(r"[<>=\[; ]", requirement, maxsplit=1)[0].lower()


def _imports() -> set[str]:
    found = set()
    for folder in SOURCES:
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    found.update(a.name.split(".")[0] for a in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    found.add(node.module.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m != "cgstore"}


def _declared(*groups: str) -> set[str]:
    names = {_name(r) for r in PROJECT["dependencies"]}
    for group in groups:
        names |= {_name(r) for r in PROJECT["optional-dependencies"][group]}
    return names - {"cgstore"}


def test_every_import_is_declared_and_every_dependency_imported():
    extras = ("btf", "sph", "gaze", "retrieval", "paraview", "zarr", "remote")
    imported = {DISTRIBUTION_OF.get(m, m.lower()) for m in _imports() - INDIRECT}
    declared = _declared(*extras) | {"dask"}
    assert imported - declared == set(), "imported but not declared"
    # fsspec's HTTP and S3 filesystems (aiobotocore: a bound that keeps pip's resolver fast),
    # dask's cluster
    unused = declared - imported - {"aiohttp", "s3fs", "aiobotocore", "distributed"}
    assert unused == set(), "declared but never imported"


def test_extras_and_install_hints_agree():
    opt = PROJECT["optional-dependencies"]
    for module, (dist, extras) in PROVIDERS.items():
        for extra in extras:
            assert dist in {_name(r) for r in opt[extra]}, (module, extra)
    assert install_hint("vtkmodules.vtkIOXML") == (
        "needs vtk (not installed): pip install 'cgstore[paraview]' (or 'cgstore[all]')"
    )
    every = {e for e in opt if e not in ("all", "test", "bench")}
    assert opt["all"] == [f"cgstore[{','.join(sorted(every, key=list(opt).index))}]"]
    assert "cgstore[all]" in opt["test"]  # the tests get every optional reader
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert "License :: OSI Approved :: MIT License" in PROJECT["classifiers"]
    assert (ROOT / "cgstore" / "py.typed").exists()


#: Runs the CLI with every non-core module made unimportable (as after ``pip install cgstore``).
_CORE_ONLY = r"""
import importlib.abc, json, sys
BLOCKED = set(json.loads(sys.argv[1]))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Block())
from cgstore.tools.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _core_only(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _CORE_ONLY, json.dumps(NOT_CORE), *argv],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )


def test_core_install_runs_demo_and_names_the_missing_extra(tmp_path):
    demo = _core_only(tmp_path, "demo", "--out", str(tmp_path / "d"))
    assert demo.returncode == 0, demo.stderr
    assert "/particles/falling_cube" in demo.stdout
    store = tmp_path / "d" / "demo.h5"
    export = _core_only(
        tmp_path,
        "export",
        "paraview",
        str(store),
        str(tmp_path / "p.pvd"),
        "--group",
        "particles/falling_cube",
    )
    assert export.returncode == 1
    assert export.stderr.strip().splitlines() == [
        "cgstore: error: ParaView export needs vtk (not installed): "
        "pip install 'cgstore[paraview]' (or 'cgstore[all]')"
    ]
    # a module imported deep inside a command: the CLI names the extra as well
    plot = _core_only(
        tmp_path, "sim", "stats", str(store), "--group", "particles/falling_cube", "--plot", "s.png"
    )
    assert plot.returncode == 1
    assert plot.stderr.strip().splitlines() == [
        "cgstore: error: cgstore sim stats needs matplotlib (not installed): "
        "pip install 'cgstore[sph]' (or 'cgstore[all]')"
    ]

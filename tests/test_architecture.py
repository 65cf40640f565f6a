"""The layer rules of ARCHITECTURE.md, checked on the source: `pytest tests/test_architecture.py`.

Every import of every module is read with :mod:`ast` (imports inside functions included), so
an upward or sideways import fails here before a reviewer has to find it.
"""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCIENCE = ("btfstore", "sims", "retrieval")
PACKAGES = ("formats", *SCIENCE, "tools")

#: What each sub-package of ``cgstore`` may import from the others.
ALLOWED: dict[str, set[str]] = {
    "formats": set(),
    "btfstore": {"formats"},
    "sims": {"formats"},
    "retrieval": {"formats"},
    "tools": {"formats", *SCIENCE},
    "cgstore": set(PACKAGES),  # the public API and `python -m cgstore` sit on top
}


def _sources() -> list[tuple[str, Path]]:
    found = [("cgstore", p) for p in sorted((ROOT / "cgstore").glob("*.py"))]
    for package in PACKAGES:
        found += [(package, p) for p in sorted((ROOT / package).rglob("*.py"))]
    return found


def _imported(path: Path, package: str, source: str | None = None) -> set[str]:
    """The first-level sub-packages of ``cgstore`` that ``path`` imports, and any bare old name."""
    text = path.read_text(encoding="utf-8") if source is None else source
    tree = ast.parse(text, str(path))
    rel = list(path.relative_to(ROOT).with_suffix("").parts)
    here = rel if package == "cgstore" else ["cgstore", *rel]
    own_package = here[:-1]  # a module's package; an __init__'s own package
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = own_package[: len(own_package) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
                modules = [module] if node.module else [f"{module}.{a.name}" for a in node.names]
            else:
                modules = [node.module or ""]
                if node.module == "cgstore":
                    modules = [f"cgstore.{a.name}" for a in node.names]
        else:
            continue
        for module in modules:
            parts = module.split(".")
            if parts[0] in PACKAGES:
                names.add(f"bare {parts[0]}")
            elif parts[0] == "cgstore" and len(parts) > 1 and parts[1] in PACKAGES:
                names.add(parts[1])
    names.discard(package)
    return names


@pytest.mark.parametrize(
    ("package", "path"), _sources(), ids=[str(p.relative_to(ROOT)) for _, p in _sources()]
)
def test_imports_follow_the_layers(package, path):
    imported = _imported(path, package)
    bare = sorted(n for n in imported if n.startswith("bare "))
    assert not bare, f"{path}: imports {bare}; write cgstore.<package> (one installed namespace)"
    wrong = sorted(imported - ALLOWED[package])
    assert not wrong, (
        f"{path.relative_to(ROOT)} ({package}) imports {wrong}; "
        f"{package} may import only {sorted(ALLOWED[package]) or 'nothing above it'}"
    )


def test_every_source_folder_is_an_installed_subpackage():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(config["tool"]["setuptools"]["packages"])
    found = {"cgstore"}
    for package in PACKAGES:
        for init in (ROOT / package).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT).parts
            found.add(".".join(("cgstore", *rel)))
    assert found == listed, (
        f"pyproject packages differ: missing {found - listed}, extra {listed - found}"
    )


def test_the_layer_checker_catches_an_upward_import():
    probe = ROOT / "formats" / "readers" / "probe.py"
    source = "from cgstore.btfstore import empca\nfrom ...sims import gaze\nfrom .. import store\n"
    assert _imported(probe, "formats", source) == {"btfstore", "sims"}
    assert _imported(probe, "formats", "import formats.store\n") == {"bare formats"}
    init = ROOT / "retrieval" / "__init__.py"
    assert _imported(init, "retrieval", "from ..tools import cli\nfrom . import search\n") == {
        "tools"
    }


def test_docstring_examples_import_the_installed_namespace():
    """A doctest importing a bare ``formats`` runs a second copy of the module (other classes)."""
    bare = re.compile(rf"^\s*(>>>|\.\.\.)\s+(from|import)\s+({'|'.join(PACKAGES)})\b")
    found = [
        f"{path.relative_to(ROOT)}:{n}"
        for _, path in _sources()
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if bare.match(line)
    ]
    assert not found, f"examples import bare package names (write cgstore.<package>): {found}"

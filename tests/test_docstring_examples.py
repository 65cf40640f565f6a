"""Run the ``Examples`` block of every module of the ``cgstore`` package (one test per module)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> list[str]:
    import cgstore

    # The sub-packages are mapped from the repository's top-level folders (package-dir),
    # so they are not below cgstore.__path__: walk each one from its own __path__.
    names = ["cgstore", "cgstore.__main__"]
    for package in ("formats", "btfstore", "sims", "retrieval", "tools"):
        name = f"cgstore.{package}"
        names.append(name)
        pkg = importlib.import_module(name)
        names += [i.name for i in pkgutil.walk_packages(pkg.__path__, prefix=f"{name}.")]
    assert len(names) > 100, names  # a walk that finds nothing would pass vacuously
    del cgstore
    return sorted(names)


@pytest.mark.parametrize("name", _modules())
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(
        module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False
    )
    assert result.failed == 0
    source = Path(module.__file__).read_text(encoding="utf-8")
    if "    Examples\n    --------" in source or "Examples\n--------" in source:
        assert result.attempted > 0, f"{name} has an Examples section that doctest did not run"

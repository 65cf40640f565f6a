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

    names = ["cgstore"]
    for info in pkgutil.walk_packages(cgstore.__path__, prefix="cgstore."):
        names.append(info.name)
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

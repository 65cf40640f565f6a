"""The retrieval package has no import cycle (the saliency registry sits above the models)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "retrieval"


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Modules of this package that ``path`` imports, anywhere in it (function bodies too)."""
    me = _module(path).split(".") if _module(path) else []
    package = me if path.name == "__init__.py" else me[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - node.level + 1]
            target = ".".join([*base, *(node.module.split(".") if node.module else [])])
            names = [f"{target}.{a.name}".strip(".") for a in node.names]
            out |= {n for n in names if n in MODULES} or {target}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
            "cgstore.retrieval"
        ):
            out.add(node.module.removeprefix("cgstore.retrieval").strip("."))
    return {m for m in out if m in MODULES}


MODULES = {_module(p) for p in ROOT.rglob("*.py")}


def test_no_import_cycle_in_retrieval():
    graph = {_module(p): _imports(p) - {_module(p)} for p in ROOT.rglob("*.py")}
    assert "saliency" in graph["describe"]
    assert "weights" in graph["saliency.gbvs"]
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph.get(m, ())):
            assert state.get(n) != 1, f"import cycle: {' -> '.join([*path, n])}"
            if n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])

"""The retrieval package has no import cycle (the saliency registry sits above the models)."""

from __future__ import annotations

from pathlib import Path

from test_import_cycles import cycles, import_graph

ROOT = Path(__file__).resolve().parents[2]


def test_no_retrieval_module_is_part_of_an_import_cycle():
    graph = import_graph(ROOT / "retrieval")
    r = "cgstore.retrieval."
    assert r + "saliency" in graph[r + "describe"]  # the registry, not the models
    assert r + "weights" in graph[r + "saliency.gbvs"]  # the models use weights ...
    assert not any(m.startswith(r + "saliency") for m in graph[r + "weights"])  # ... never back
    assert cycles(graph) == []

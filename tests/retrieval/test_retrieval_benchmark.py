"""benchmarks/retrieval.py: runs without the optional FAISS; its protocol tables and AP fit."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "retrieval.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("retrieval_benchmark", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # puts benchmarks/ on sys.path for its helpers
    return mod


@pytest.fixture(scope="module")
def proto(bench):
    import _retrieval_protocol

    return _retrieval_protocol


def test_latency_without_faiss_skips_its_rows(bench, tiny_index, tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "_faiss", lambda: None)  # as on a machine without faiss-cpu
    monkeypatch.setattr(bench, "_timeit", lambda fn, repeats: (0.0, 0.0, 0.0, fn()))  # no timing
    _, out = tiny_index
    lat = bench.latency(out, tmp_path, [200], 1, 0)
    assert lat["faiss"].startswith("rows skipped: faiss is not installed")
    methods = {r["method"] for r in lat["rows"]}
    assert "NHOG canberra" in methods and not any("FAISS" in m for m in methods)
    # the VA rows (streamed and packed float32) are checked against the float64 brute force
    checks = [r["check"] for r in lat["rows"] if r["method"].startswith("VA-NHOG")]
    assert checks == [
        "top-10 = float64 brute force: True",  # streamed
        "top-10 = float64 brute force: True",  # packed float32
        "top-10 = float64 brute force on float16 values: True",
    ], checks
    summary = bench.summary_rows(lat)
    assert len(summary) == 4  # (plain, VA) x (packed float32, packed float16)
    assert all(r["peer"] == bench.FAISS_NOTE and r["ratio"] is None for r in summary)
    assert summary[1]["error"] == "top-10 = float64 brute force: True"


def test_protocol_tables_intervals_and_ap_fit(proto, tiny_index):
    from cgstore.retrieval.evaluate import DISPLAY, evaluate

    _, out = tiny_index
    t = proto.evaluation_tables(out, DISPLAY, evaluate)
    assert {x["query_domain"] for x in t["tables"]} == {"photo", "sketch"}
    assert "[" in t["tables"][0]["rows"][0]["P@10"]  # mean [low, high]
    assert {g["descriptor"] for g in t["va_gain"]} == {"SP-SIFT", "GIST", "NHOG"}
    fit = {r["AP divisor"]: r for r in t["ap_fit"]}
    assert set(fit) == {"R", "min(k,R)", "hits"}
    assert fit["R"]["largest AP@10 possible with R=49"] < fit["R"]["paper's largest AP@10"]


def test_faithfulness_variants_describe_the_same_images(proto, tiny_index, tmp_path):
    _, out = tiny_index
    rows = proto.faithfulness(out, tmp_path)
    assert [r["choice"] for r in rows] == [c[0] for c in proto.CHOICES]
    for r in rows:
        assert set(r["effect"]) == set(proto.FAITHFUL_METHODS)
        assert all(-1 <= v <= 1 for v in r["effect"].values())
    # the HOG grid changes NHOG, never GIST (same images, same GIST settings)
    hog = rows[2]["effect"]
    assert hog["gist"] == 0.0 and hog["va-gist"] == 0.0

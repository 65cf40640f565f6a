"""benchmarks/summarize.py: RESULTS.md from results/*.json, with and without summary rows."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "summarize.py"


def _table(md: str, heading: str) -> list[list[str]]:
    """The cells of the markdown table under ``## heading``."""
    body = md.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    lines = [ln for ln in body.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip("|").split(" | ")] for ln in lines]


def test_summary_rows_and_fallback(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    machine = {
        "python": "3.11.7",
        "cpus": 2,
        "date": "2026-12-25 12:00:00",
        "load_average": [3.5, 2.0, 1.0],
        "git_commit": "abc1234",
    }
    fast = {
        "machine": machine,
        "summary": [
            {
                "method": "VA-NHOG canberra, packed float16",
                "size": "10000 images",
                "peer": "FAISS IndexFlat METRIC_Canberra",
                "wall_s": 0.0123456,
                "peer_wall_s": 0.5,
                "cpu_s": 0.011,
                "error": "top-10 = brute force: True",
                "ratio": 0.0246912,
                "load": 7.25,
            },
            {"method": "merge | k=128", "ratio": 0.7, "ratio_of": "CPU", "date": "2026-12-24"},
        ],
        "rows": [],
    }
    (results / "retrieval.json").write_text(json.dumps(fast))
    (results / "store_io.json").write_text(json.dumps({"machine": machine, "rows": [], "size": 1}))
    (results / "broken.json").write_text("{not json")
    out = tmp_path / "RESULTS.md"
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--results", str(results), "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert str(out) in run.stdout
    md = out.read_text()
    header, rule, first, second = _table(md, "retrieval")
    assert header == [
        "method",
        "size",
        "peer",
        "wall [s]",
        "peer wall [s]",
        "CPU [s]",
        "error",
        "ratio",
        "load",
        "date",
        "commit",
    ]
    assert first == [
        "VA-NHOG canberra, packed float16",
        "10000 images",
        "FAISS IndexFlat METRIC_Canberra",
        "0.01235",
        "0.5",
        "0.011",
        "top-10 = brute force: True",
        "0.02469",
        "7.25",
        "2026-12-25 12:00:00",  # from the file's machine block
        "abc1234",
    ]
    # a pipe in a cell is escaped; a ratio of something else says what; the row's date wins;
    # a row without its own load gets the file's 1-minute load
    assert second[0] == "merge \\| k=128" and second[7] == "0.7 (CPU)"
    assert second[8] == "3.5" and second[9] == "2026-12-24" and second[10] == "abc1234"
    assert "`store_io.json` has no summary rows; top-level keys: `machine`, `rows`, `size`." in md
    assert "`broken.json`: not readable as JSON" in md
    # sections in file-name order
    assert md.index("## broken") < md.index("## retrieval") < md.index("## store_io")


def test_no_results_folder(tmp_path):
    out = tmp_path / "RESULTS.md"
    subprocess.run(
        [sys.executable, str(SCRIPT), "--results", str(tmp_path / "none"), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    assert "No results in `none/` yet" in out.read_text()

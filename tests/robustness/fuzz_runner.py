"""Run mutation-fuzz cases in bounded child processes and count the outcomes.

As a script it runs thousands of cases (the long mode)::

    .venv/bin/python tests/robustness/fuzz_runner.py --cases 3000 --jobs 2 --json fuzz.json

Outcomes: ``ok`` (exit 0), ``error`` (exit 1, one ``cgstore: error:`` line that
names the file) are the contract; anything else (``traceback:<Type>``,
``memory``, ``hang``, ``signal:<NAME>``, ``unnamed``, ``exit<N>``) breaks it.
"""

from __future__ import annotations

import argparse
import collections
import json
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from fuzz_corpus import Case, build_seeds, make_cases, materialize  # noqa: E402

#: Address-space bound of a child [bytes] and time bound of one case [s].
MEMORY_BYTES = 4 << 30
CASE_SECONDS = 30
OK_OUTCOMES = ("ok", "error")


def _batch_json(cases: list[Case], files: dict[str, Path], work: Path) -> list[dict]:
    return [
        {
            "id": c.case_id,
            "path": str(files[c.case_id]),
            "options": list(c.seed.options),
            "commands": [list(cmd) for cmd in c.seed.commands],
            "out_dir": str(work / "out" / c.case_id),
        }
        for c in cases
    ]


def _launch(batch: list[dict], work: Path, tag: str) -> tuple[subprocess.Popen, Path]:
    batch_path = work / f"batch{tag}.json"
    results = work / f"results{tag}.jsonl"
    batch_path.write_text(json.dumps(batch))
    results.write_text("")
    cmd = [
        sys.executable,
        str(HERE / "fuzz_child.py"),
        str(batch_path),
        str(results),
        str(MEMORY_BYTES),
        str(CASE_SECONDS),
    ]
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    import os

    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, **env},
        cwd=work,
    )
    return proc, results


def _collect(proc: subprocess.Popen, results: Path, batch: list[dict]) -> tuple[dict, list]:
    _, stderr = proc.communicate()
    done: dict[str, dict] = {}
    started = None
    for line in results.read_text().splitlines():
        rec = json.loads(line)
        if "start" in rec:
            started = rec["start"]
        else:
            done[rec["end"]] = rec
            started = None
    rest = [c for c in batch if c["id"] not in done]
    if proc.returncode != 0 and started is not None:
        rc = proc.returncode
        if rc == -signal.SIGALRM:
            outcome = "hang"
        elif rc < 0:
            outcome = f"signal:{signal.Signals(-rc).name}"
        else:
            outcome = f"child-exit{rc}"
        tail = stderr.decode(errors="replace").strip().splitlines()[-1:] or [""]
        done[started] = {"end": started, "outcome": outcome, "message": tail[0][:300]}
        rest = [c for c in rest if c["id"] != started]
    elif rest:  # the child died before its first case (e.g. an import failed)
        raise RuntimeError(f"fuzz child failed: {stderr.decode(errors='replace')[-2000:]}")
    return done, rest


def run_cases(
    cases: list[Case], work: Path, *, batch_size: int = 50, jobs: int = 2
) -> dict[str, dict]:
    """Run ``cases`` in up to ``jobs`` child processes; ``{case_id: result}``."""
    files = {c.case_id: materialize(c, work / "cases") for c in cases}
    pending = _batch_json(cases, files, work)
    queue = [pending[i : i + batch_size] for i in range(0, len(pending), batch_size)]
    results: dict[str, dict] = {}
    running: list[tuple[subprocess.Popen, Path, list[dict]]] = []
    launched = 0
    while queue or running:
        while queue and len(running) < jobs:
            batch = queue.pop(0)
            proc, res = _launch(batch, work, str(launched))
            launched += 1
            running.append((proc, res, batch))
        proc, res, batch = running.pop(0)
        done, rest = _collect(proc, res, batch)
        results.update(done)
        if rest:
            queue.insert(0, rest)
    for c in cases:
        results[c.case_id].update(
            seed=c.seed.name, reader=c.seed.reader, mutation=c.mutation, detail=c.detail
        )
    return results


def summarize(results: dict[str, dict]) -> dict:
    """Counts per outcome overall and per reader."""
    overall = collections.Counter(r["outcome"] for r in results.values())
    per_reader: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for r in results.values():
        per_reader[r["reader"]][r["outcome"]] += 1
    return {
        "cases": len(results),
        "outcomes": dict(sorted(overall.items())),
        "per_reader": {k: dict(sorted(v.items())) for k, v in sorted(per_reader.items())},
    }


def failures(results: dict[str, dict]) -> list[str]:
    """One line per case that broke the contract."""
    return [
        f"{cid} {r['seed']} {r['mutation']} {r['detail']}: {r['outcome']}: {r['message']}"
        for cid, r in sorted(results.items())
        if r["outcome"] not in OK_OUTCOMES
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--batch", type=int, default=50)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--show", type=int, default=40, help="failures to print")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="cgstore-fuzz-") as tmp:
        work = Path(tmp)
        seeds = build_seeds(work / "seeds")
        cases = make_cases(seeds, args.cases, global_seed=args.seed)
        results = run_cases(cases, work, batch_size=args.batch, jobs=args.jobs)
    summary = summarize(results)
    bad = failures(results)
    print(json.dumps(summary, indent=1))
    for line in bad[: args.show]:
        print(line)
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "failures": bad}, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

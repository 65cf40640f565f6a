"""Child process of the fuzz runner: runs a batch of cases through the cgstore CLI.

Usage: ``python fuzz_child.py BATCH.json RESULTS.jsonl MEMORY_BYTES SECONDS``.
The address space is limited to ``MEMORY_BYTES`` (``resource.RLIMIT_AS``) and
each case to ``SECONDS`` by ``SIGALRM`` with its default action, so a hang
(even inside C code) kills the process. Before each case a ``start`` line and
after it an ``end`` line go to RESULTS, flushed: a case that started and never
ended is the one that crashed or hung the child.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import shutil
import signal
import sys
import traceback


def _classify(path: str, rc: int, err: str) -> tuple[str, str]:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("cgstore: error:")]
    if rc == 0:
        return "ok", ""
    if rc == 1 and len(errors) == 1:
        msg = errors[0]
        name = os.path.basename(path)
        if path in msg or name in msg:
            return "error", msg
        return "unnamed", msg
    return f"exit{rc}", " | ".join(lines[-3:])


def _run_case(main, case: dict) -> dict:
    out_dir = case["out_dir"]
    os.makedirs(out_dir, exist_ok=True)
    outcome, message = "ok", ""
    for i, command in enumerate(case["commands"]):
        out = os.path.join(out_dir, f"out{i}.h5")
        argv = [*command, case["path"], out, "--force"]
        if command == ["convert"]:
            argv += [a for opt in case["options"] for a in ("--option", opt)]
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                rc = main(argv)
        except MemoryError:
            return {"outcome": "memory", "message": "MemoryError"}
        except BaseException as exc:  # the contract violation this harness looks for
            tb = traceback.extract_tb(exc.__traceback__)
            frame = tb[-1] if tb else None
            at = f"{os.path.basename(frame.filename)}:{frame.lineno}" if frame else "?"
            return {
                "outcome": f"traceback:{type(exc).__name__}",
                "message": f"{str(exc)[:200]} at {at}",
            }
        outcome, message = _classify(case["path"], rc, err.getvalue())
        if outcome != "ok":
            break
    shutil.rmtree(out_dir, ignore_errors=True)
    return {"outcome": outcome, "message": message[:300]}


def main() -> None:
    batch_path, results_path, memory, seconds = sys.argv[1:5]
    memory, seconds = int(memory), int(seconds)
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    import dask.array  # noqa: F401  (imported before the clock of the first case starts)
    import h5py  # noqa: F401
    import xarray  # noqa: F401
    from cgstore.tools.cli import main as cli_main

    cases = json.loads(open(batch_path).read())
    with open(results_path, "a", buffering=1) as res:
        for case in cases:
            res.write(json.dumps({"start": case["id"]}) + "\n")
            res.flush()
            signal.alarm(seconds)
            result = _run_case(cli_main, case)
            signal.alarm(0)
            res.write(json.dumps({"end": case["id"], **result}) + "\n")
            res.flush()


if __name__ == "__main__":
    main()

"""Kill an in-place store update at every one of its writes (run as a script by the tests).

    python inplace_kill_sweep.py BASE.h5 OUT_DIR SCENARIO [EVERY]

For every write the HDF5 library makes to the store during the update (the
in-place writer opens it through h5py's ``fileobj`` driver on a
:class:`~cgstore.formats.journal.JournaledFile`, which the child replaces by
a counting one), one forked child runs the update and SIGKILLs itself there:
before the write (``"before"``), after the journal saved the old bytes it
overwrites (``"journaled"``), or after the part of it up to the next 4 KiB
page boundary (``"torn"``: Linux checks for a fatal signal between pages of a
write, so a killed ``pwrite`` can stop there, never inside a page). Then one
child per named point of :mod:`cgstore.formats.inplace` dies there.
``OUT_DIR/cases.json`` lists every case file. The journal is not fsynced
(``durable=False``): that orders writes for a power loss, which a kill is not.
With ``EVERY`` > 1, the writes that only add bytes past the old end of the
file before the named point ``"staged"`` (the new groups written below the
staging group and flushed, none published) are sampled every ``EVERY``-th;
every write that overwrites bytes of the old file, and every write from
``"staged"`` on (the publishing), is always swept.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import sys
from pathlib import Path

PAGE = 4096
CHECKPOINTS = (
    "staged",
    "before-move-old",
    "old-moved-away",
    "new-linked",
    "staging-deleted",
    "committed",
)


def scenario_datasets(name: str) -> dict:
    """What each scenario writes (replace_group): a new group, a replaced one, or both."""
    from cgstore.formats.samples import sample_btf, sample_particles

    new_btf = sample_btf(n_dirs=4, size=16, seed=7)
    if name == "add":
        return {"btf/new": new_btf}
    if name == "replace":
        return {"btf/old": new_btf}
    if name == "both":  # one group replaced, one added below a parent that is new too
        return {"btf/old": new_btf, "runs/new": sample_particles(n_side=3, n_frames=2, seed=9)}
    raise SystemExit(f"unknown scenario {name!r}")


def killing_file(kill_at: int, how: str, counter: list[int], record: list | None):
    """A :class:`JournaledFile` factory whose ``kill_at``-th write (1-based) kills the process.

    ``how``: ``"before"`` (nothing of that write done), ``"journaled"`` (its old
    bytes saved, the write not started) or ``"torn"`` (old bytes saved, the write
    done up to the next page boundary).
    """
    from cgstore.formats.journal import JournaledFile

    class KillingFile(JournaledFile):
        def _save_old_bytes(self, start: int, end: int) -> None:
            counter[0] += 1
            if record is not None:
                record.append((start, end - start, start < self.old_size))
            if counter[0] == kill_at and how == "before":
                os.kill(os.getpid(), signal.SIGKILL)
            super()._save_old_bytes(start, end)

        def write(self, data) -> int:
            at = self.tell()
            self._save_old_bytes(at, at + len(data))
            if counter[0] == kill_at:
                cut = (at // PAGE + 1) * PAGE - at
                if how == "torn" and cut < len(data):
                    io.FileIO.write(self, bytes(memoryview(data)[:cut]))
                os.kill(os.getpid(), signal.SIGKILL)
            return io.FileIO.write(self, data)

    return lambda path: KillingFile(path, durable=False)


def _update(path: Path, datasets: dict) -> None:
    from cgstore.formats import store

    store.write_datasets(path, datasets, if_exists="replace_group", compression="none")


def _run_child(path: Path, datasets: dict, kill_at: int, how: str, point: str | None) -> int:
    """Fork; the child updates ``path`` and dies where told. The child's wait status."""
    from cgstore.formats import inplace, store

    counter = [0]
    marks: dict[str, int] = {}
    pid = os.fork()
    if pid == 0:
        try:
            if point is None:
                record = [] if kill_at == 0 else None
                store._journaled_file = killing_file(kill_at, how, counter, record)
                if kill_at == 0:  # the dry run: where each named point falls

                    def note(name: str) -> None:
                        marks.setdefault(name, counter[0])

                    inplace._checkpoint = note
            else:

                def die(name: str) -> None:
                    if name == point:
                        os.kill(os.getpid(), signal.SIGKILL)

                inplace._checkpoint = die
            _update(path, datasets)
            if point is None and kill_at == 0:
                (path.parent / f"{path.name}.writes").write_text(
                    json.dumps({"writes": record, "marks": marks})
                )
        except BaseException:
            os._exit(3)
        os._exit(0)
    return os.waitpid(pid, 0)[1]


def main(base: str, out_dir: str, scenario: str, every: str = "1") -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    datasets = scenario_datasets(scenario)
    dry = out / "dry.h5"
    shutil.copyfile(base, dry)
    status = _run_child(dry, datasets, 0, "", None)
    if status != 0:
        raise SystemExit(f"the update without a kill failed (wait status {status})")
    dry_run = json.loads((out / "dry.h5.writes").read_text())
    writes, marks = dry_run["writes"], dry_run["marks"]
    n_writes, staged = len(writes), dry_run["marks"]["staged"]
    step = max(1, int(every))
    keep = {
        k
        for k, (_at, _size, overwrites) in enumerate(writes, 1)
        if overwrites or k >= staged or k % step == 0 or k == 1
    }
    cases = []
    # a write within one page cannot be torn: killed, it is either done or not
    jobs = []
    for k, (at, size, overwrites) in enumerate(writes, 1):
        if k in keep:
            jobs.append((k, "before", None))
            if overwrites:
                jobs.append((k, "journaled", None))
            if (at + size - 1) // PAGE > at // PAGE:
                jobs.append((k, "torn", None))
    jobs += [(0, "", point) for point in CHECKPOINTS]
    for kill_at, how, point in jobs:
        label = point or f"write{kill_at:04d}-{how}"
        path = out / f"{label}.h5"
        shutil.copyfile(base, path)
        status = _run_child(path, datasets, kill_at, how, point)
        killed = os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
        if not killed and point not in ("before-move-old", "old-moved-away"):
            raise SystemExit(f"{label}: the writer was not killed (wait status {status})")
        cases.append({"label": label, "path": str(path), "killed": killed})
    (out / "cases.json").write_text(
        json.dumps({"writes": n_writes, "marks": marks, "dry": str(dry), "cases": cases})
    )


if __name__ == "__main__":
    main(*sys.argv[1:5])

"""kill -9 at every write of an in-place update: the store is restored byte for byte.

``inplace_kill_sweep.py`` (a subprocess) runs one in-place update of a small
store, which replaces ``/btf/old`` and adds ``/runs/new`` below a new parent,
and kills it before, during and after each of its writes to the file, and at
each named point of :mod:`cgstore.formats.inplace`. Every killed store must
then, once any cgstore reader has opened it (which rolls the journal back), be
the old file byte for byte, so every other group is byte-identical and h5py,
netCDF-C (``ncdump -h``, netCDF4-python, in subprocesses) and ``h5dump`` read
it; a kill after the commit leaves the new groups, readable by all of them.
What the killed files look like *before* the roll-back is measured, not
assumed: :func:`raw_state` reports it (README quotes the sweep).

By default the writes that only add bytes past the old end of the file are
sampled (every write that overwrites old bytes, and every publishing write, is
swept); ``pytest -m fuzz`` sweeps every write.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from cgstore.formats import journal, store
from store_snapshot import root_members, snapshot, without

HERE = Path(__file__).resolve().parent
TARGETS = ["/btf/old", "/runs/new"]
NETCDF4_READ_ALL = r"""
import json, sys
import netCDF4
def walk(g):
    for v in g.variables.values():
        v.set_auto_mask(False)
        v[...]
    for sub in g.groups.values():
        walk(sub)
for path in json.loads(sys.argv[1]):
    with netCDF4.Dataset(path) as ds:
        walk(ds)
print("ok")
"""


def _base(path: Path) -> None:
    from cgstore.formats.samples import sample_btf, sample_gaze, sample_particles

    store.write_datasets(
        path,
        {
            "btf/old": sample_btf(n_dirs=4, size=16, seed=1),
            "gaze/walk": sample_gaze(duration_s=1.0, seed=2),
            "particles/keep": sample_particles(n_side=3, n_frames=2, seed=3),
        },
        compression="none",
    )


def run_sweep(folder: Path, every: int) -> dict:
    """Build the base store in ``folder`` and kill updates of copies of it (see module doc)."""
    base = folder / "base.h5"
    _base(base)
    out = folder / "cases"
    subprocess.run(
        [
            sys.executable,
            str(HERE / "inplace_kill_sweep.py"),
            str(base),
            str(out),
            "both",
            str(every),
        ],
        check=True,
        timeout=900,
    )
    found = json.loads((out / "cases.json").read_text())
    found["base"] = str(base)
    return found


def raw_state(case: dict, base_snapshot: dict) -> dict:
    """What a killed store is before any roll-back: does h5py read it, other groups intact?"""
    path = case["path"]
    state = {"journal": journal.journal_path(path).exists()}
    try:
        now = snapshot(path)
    except (OSError, KeyError, RuntimeError, ValueError):
        state.update(h5py=False, others_identical=False)
    else:
        others = without(now, [*TARGETS, "/runs"]) == without(base_snapshot, [*TARGETS, "/runs"])
        state.update(h5py=True, others_identical=others)
    if shutil.which("ncdump"):
        done = subprocess.run(["ncdump", "-h", path], capture_output=True, timeout=60)
        state["ncdump"] = done.returncode == 0
    return state


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> dict:
    return run_sweep(tmp_path_factory.mktemp("kill"), every=60)


def _check_sweep(sweep: dict) -> None:
    base_bytes = Path(sweep["base"]).read_bytes()
    new = snapshot(sweep["dry"])
    assert without(new, TARGETS) != {} and new != snapshot(sweep["base"])
    restored = []
    for case in sweep["cases"]:
        path, label = case["path"], case["label"]
        if label == "committed":
            assert not journal.journal_path(path).exists()
        else:
            assert journal.journal_path(path).exists(), f"{label}: killed with no journal left"
        listed = [d.group for d in store.list_datasets(path)]  # a reader: rolls back first
        assert not journal.journal_path(path).exists(), label
        assert not any(".cgstore-tmp-" in m for m in root_members(path)), label
        if label == "committed":
            assert snapshot(path) == new
            assert listed == ["/btf/old", "/gaze/walk", "/particles/keep", "/runs/new"]
        else:
            assert Path(path).read_bytes() == base_bytes, f"{label}: not the old file"
            restored.append(path)
    assert len(restored) == len(sweep["cases"]) - 1
    committed = [c["path"] for c in sweep["cases"] if c["label"] == "committed"]
    for path in [sweep["base"], *committed]:  # what every killed store now is, in foreign readers
        for tool in (["ncdump", "-h"], ["h5dump"]):
            if shutil.which(tool[0]):
                done = subprocess.run([*tool, path], capture_output=True, timeout=60)
                assert done.returncode == 0, f"{path}: {tool[0]} fails: {done.stderr[-300:]!r}"
    done = subprocess.run(
        [sys.executable, "-c", NETCDF4_READ_ALL, json.dumps([sweep["base"], *committed])],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


def test_kill_at_sampled_writes_and_every_publishing_write(sweep):
    assert sweep["writes"] > 50 and len(sweep["cases"]) > 20
    _check_sweep(sweep)


@pytest.mark.fuzz
def test_kill_at_every_write(tmp_path):
    _check_sweep(run_sweep(tmp_path, every=1))


def test_a_killed_writers_staging_group_is_never_listed(tmp_path):
    """Without its journal (lost), a killed writer's staging group is ignored, then cleaned."""
    import xarray as xr
    from cgstore.formats.inspect import describe_store, validate_store
    from cgstore.formats.samples import sample_btf

    path = tmp_path / "s.h5"
    _base(path)
    with store.update(path) as st:  # stage, then stop before publishing: what a kill leaves
        st.write_dataset("btf/new", sample_btf(n_dirs=4, size=16, seed=5))
        st._h5.flush()
        staging = st._staging
        shutil.copyfile(path, tmp_path / "left.h5")
    left = tmp_path / "left.h5"
    assert staging.lstrip("/") in root_members(left)
    expected = ["/btf/old", "/gaze/walk", "/particles/keep"]
    assert [d.group for d in store.list_datasets(left)] == expected
    with xr.open_datatree(left, engine="cgstore") as tree:
        assert sorted(n.path for n in tree.subtree if n.has_data) == expected
    assert [g["path"] for g in describe_store(left)["groups"]] == expected
    assert [g["path"] for g in validate_store(left)["groups"]] == expected
    with pytest.raises(Exception, match="no dataset group"):
        store.open_dataset(left, staging)
    before = snapshot(left)
    store.write_dataset(left, "btf/other", sample_btf(n_dirs=4, size=16, seed=6))
    assert not any(m.startswith(".cgstore-tmp-") for m in root_members(left))
    assert without(snapshot(left), ["/btf/other"]) == before

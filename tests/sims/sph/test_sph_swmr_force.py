"""``sim run --swmr --force`` replaces the run's group only: other groups of the store are kept
(a SWMR-format store) or the run is refused with one line (a default-format store)."""

from __future__ import annotations

import json

import h5py
import numpy as np
from cgstore.formats import store, swmr
from cgstore.formats.samples import sample_btf
from cgstore.sims.sph.scenes import dam_break
from cgstore.tools.cli import main


def _scene(tmp_path):
    sc = dam_break(resolution=4)
    sc["output"] = {"steps": 4, "frame_every": 2, "t_end": None}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(sc))
    return str(path)


def _run(scene, out, *extra):
    return main(["sim", "run", scene, str(out), "--steps", "4", "--no-progress", "--swmr", *extra])


def test_swmr_force_replaces_the_run_and_keeps_other_groups(tmp_path, capsys):
    scene, out = _scene(tmp_path), tmp_path / "runs.h5"
    assert _run(scene, out, "--group", "particles/a") == 0
    assert _run(scene, out, "--group", "particles/b") == 0  # a second run beside the first
    with store.open_dataset(out, "particles/b") as ds:
        before = {k: v.values.copy() for k, v in ds.data_vars.items()}
    assert _run(scene, out, "--group", "particles/a") == 1
    assert "particles/a: group already exists; pass --force" in capsys.readouterr().err
    assert _run(scene, out, "--group", "particles/a", "--force") == 0
    assert swmr.is_swmr_format(out)
    assert [d.group for d in store.list_datasets(out)] == ["/particles/a", "/particles/b"]
    with store.open_dataset(out, "particles/b") as ds:
        assert set(before) == set(ds.data_vars)
        for name, values in before.items():
            np.testing.assert_array_equal(ds[name].values, values, err_msg=name)
    with store.open_dataset(out, "particles/a") as ds:
        assert ds.sizes["frame"] == 3 and np.isfinite(ds["position"].values).all()
    # the replaced run streams in SWMR mode like a new one: a SWMR reader sees every frame
    with h5py.File(out, "r", libver=swmr.SWMR_LIBVER, swmr=True) as f:
        assert f["particles/a/time"].shape == (3,)


def test_swmr_force_refuses_a_default_format_store_with_other_groups(tmp_path, capsys):
    scene, out = _scene(tmp_path), tmp_path / "mixed.h5"
    store.write_dataset(out, "btf/sample", sample_btf())
    data = out.read_bytes()
    assert not swmr.is_swmr_format(out)
    assert _run(scene, out, "--force") == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "not in the HDF5 1.10 (SWMR) file format" in err and "/btf/sample" in err
    assert out.read_bytes() == data  # nothing deleted, nothing written
    # a default-format store holding only the run's own group is simply recreated
    plain = tmp_path / "plain.h5"
    assert main(["sim", "run", scene, str(plain), "--steps", "4", "--no-progress"]) == 0
    assert _run(scene, plain, "--force") == 0
    assert swmr.is_swmr_format(plain)
    assert [d.group for d in store.list_datasets(plain)] == ["/particles/dam_break"]

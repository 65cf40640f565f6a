"""Bad input gets one clear error naming file, group and variable; the CLI exits 1 with one line."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr
from cgstore.formats import store
from cgstore.formats.errors import SchemaError, StoreError
from cgstore.tools.cli import main


def _not_hdf5(tmp: Path, src: Path) -> Path:
    p = tmp / "notes.h5"
    p.write_text("this is a text file, not HDF5\n")
    return p


def _truncated(tmp: Path, src: Path) -> Path:
    p = tmp / "truncated.h5"
    data = src.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    return p


def _edit(fn):
    def make(tmp: Path, src: Path) -> Path:
        p = tmp / "edited.h5"
        shutil.copy(src, p)
        with h5py.File(p, "a") as f:
            fn(f)
        return p

    return make


def _wrong_dims(tmp: Path, src: Path) -> Path:
    p = tmp / "wrongdims.h5"
    ds = xr.Dataset(
        {"reflectance": (("light", "view", "y", "x"), np.zeros((2, 2, 3, 3), np.float32))},
        coords={
            "light_theta": ("light", [0.0, 1.0]),
            "light_phi": ("light", [0.0, 0.0]),
            "view_theta": ("view", [0.0, 1.0]),
            "view_phi": ("view", [0.0, 0.0]),
        },
        attrs={
            "cgstore_kind": "btf",
            "cgstore_version": 1,
            "color_space": "linear_rgb",
            "sampling": "x",
        },
    )
    ds.to_netcdf(p, group="btf/bad", engine="h5netcdf")
    with h5py.File(p, "a") as f:
        f.attrs["cgstore_version"] = 1
    return p


def _wrong_size(tmp: Path, src: Path) -> Path:
    p = tmp / "wrongsize.h5"
    n = 3
    ds = xr.Dataset(
        {"position": (("frame", "particle", "space"), np.zeros((1, n, 4), np.float32))},
        attrs={"cgstore_kind": "particles", "cgstore_version": 1},
    )
    ds.to_netcdf(p, group="particles/bad", engine="h5netcdf")
    with h5py.File(p, "a") as f:
        f.attrs["cgstore_version"] = 1
    return p


def _set_attr(name, value):
    def fn(f):
        f["btf/sample"].attrs[name] = value

    return fn


def _delete(path):
    def fn(f):
        del f[path]

    return fn


# (case id, file maker, group, expected exception, expected message regex)
CASES = [
    ("not-hdf5", _not_hdf5, "btf/sample", StoreError, r"notes\.h5: not an HDF5 file"),
    ("truncated", _truncated, "btf/sample", StoreError, r"truncated or damaged"),
    (
        "missing-group",
        lambda t, s: s,
        "btf/nothere",
        StoreError,
        r"no dataset group '/btf/nothere'; the store has /btf/sample",
    ),
    (
        "wrong-kind",
        _edit(_set_attr("cgstore_kind", "teapot")),
        "btf/sample",
        SchemaError,
        r"/btf/sample: unknown cgstore_kind 'teapot'; expected one of btf, ",
    ),
    (
        "missing-variable",
        _edit(_delete("btf/sample/reflectance")),
        "btf/sample",
        SchemaError,
        r"/btf/sample: variable 'reflectance': required variable is missing",
    ),
    (
        "wrong-dims",
        _wrong_dims,
        "btf/bad",
        SchemaError,
        r"variable 'reflectance': expected dims \(light, view, channel, y, x\), "
        r"found \(light, view, y, x\)",
    ),
    (
        "wrong-size",
        _wrong_size,
        "particles/bad",
        SchemaError,
        r"/particles/bad: dimension 'space' has size 4, expected 3",
    ),
    (
        "newer-version",
        _edit(_set_attr("cgstore_version", 7)),
        "btf/sample",
        SchemaError,
        r"cgstore_version is 7, newer than the 'btf' schema version 1",
    ),
    (
        "bad-attribute",
        _edit(_set_attr("color_space", "cmyk")),
        "btf/sample",
        SchemaError,
        r"attribute 'color_space' is 'cmyk', expected one of linear_rgb",
    ),
]


@pytest.fixture()
def btf_store(tmp_path, sample_datasets) -> Path:
    path = tmp_path / "btf.h5"
    store.write_datasets(path, {"btf/sample": sample_datasets["btf/sample"]})
    return path


@pytest.mark.parametrize(
    ("make", "group", "error", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_open_dataset_errors(tmp_path, btf_store, make, group, error, message):
    bad = make(tmp_path, btf_store)
    with pytest.raises(error, match=message):
        xr.open_dataset(bad, group=group, engine="cgstore")


@pytest.mark.parametrize(
    ("make", "group", "error", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_cli_reports_one_line_and_exit_1(tmp_path, btf_store, capsys, make, group, error, message):
    import re

    bad = make(tmp_path, btf_store)
    for args in (["inspect", str(bad), group], ["validate", str(bad)]):
        if args[0] == "validate" and "nothere" in group:
            continue  # validate checks the whole file, which is fine here
        code = main(args)
        err = capsys.readouterr().err
        assert code == 1, args
        assert "Traceback" not in err
        assert err.startswith("cgstore: error: ")
        assert err.count("\n") == 1
        assert re.search(message, err), err


def test_unwritable_output_path(tmp_path, sample_datasets, capsys):
    target = tmp_path / "no" / "such" / "dir" / "out.h5"
    with pytest.raises(StoreError, match=r"out\.h5: cannot write, directory .* does not exist"):
        store.write_datasets(target, {"btf/a": sample_datasets["btf/sample"]})
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    with pytest.raises(StoreError, match=r"cannot write, .*afile is not a directory"):
        store.write_datasets(blocker / "out.h5", {"btf/a": sample_datasets["btf/sample"]})


def test_existing_output_without_force(tmp_path, btf_store, capsys):
    target = tmp_path / "exists.h5"
    target.write_bytes(b"precious")
    code = main(["convert", str(btf_store), str(target)])
    err = capsys.readouterr().err
    assert code == 1
    assert err == f"cgstore: error: {target}: already exists; pass --force to replace it\n"
    assert target.read_bytes() == b"precious"
    assert main(["convert", str(btf_store), str(target), "--force"]) == 0
    assert store.list_datasets(target)[0].group == "/btf/sample"


def test_schema_error_lists_every_problem(sample_datasets):
    from cgstore.formats.schemas import get_schema, validate

    ds = sample_datasets["btf/sample"].drop_vars(["light_phi", "view_phi"])
    with pytest.raises(SchemaError, match=r"'light_phi'.*and 1 more problems.*'view_phi'"):
        validate(ds, get_schema("btf"))


def test_constructor_rejects_wrong_shapes():
    from cgstore.formats.schemas import btf

    with pytest.raises(
        SchemaError,
        match=r"variable 'reflectance' of a 'btf' dataset: expected "
        r"5 dims",
    ):
        btf.from_numpy(np.zeros((2, 2, 4, 4)), [0, 1], [0, 0], [0, 1], [0, 0])


def test_locked_file_is_reported_as_locked(btf_store):
    import subprocess
    import sys

    from cgstore.formats.store import open_h5

    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time, h5py\n"
            "f = h5py.File(sys.argv[1], 'a')\nprint('held', flush=True)\ntime.sleep(60)",
            str(btf_store),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"  # another process writes the file
        with pytest.raises(StoreError, match=r"btf\.h5: is locked by another process"):
            open_h5(btf_store, "a")
    finally:
        holder.kill()
        holder.wait(timeout=30)

"""Damaged or foreign Zarr stores: one line naming the store, the array and what is missing."""

from __future__ import annotations

import json
import re

import pytest
import xarray as xr
from cgstore.formats import inspect, samples, store
from cgstore.formats.errors import FormatError, SchemaError, StoreError


@pytest.fixture()
def zs(tmp_path):
    path = tmp_path / "db.zarr"
    store.write_datasets(
        path,
        {"gaze/walk": samples.sample_gaze(), "particles/cube": samples.sample_particles(n_side=4)},
    )
    return path


def _edit(path, change):
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _open(zs, group="gaze/walk"):
    with xr.open_dataset(zs, group=group, engine="cgstore") as ds:
        return ds.load()


def _one_line(exc) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_a_newer_store_version_is_refused(zs):
    _edit(zs / "zarr.json", lambda d: d["attributes"].update(cgstore_version=99))
    with pytest.raises(StoreError) as err:
        _open(zs)
    assert _one_line(err) == (
        f"{zs}: root cgstore_version is 99, newer than the store version "
        f"{store.STORE_VERSION} this cgstore knows; upgrade cgstore to read it"
    )
    with pytest.raises(StoreError, match="newer than the store version"):
        store.write_dataset(zs, "gaze/other", samples.sample_gaze())  # never written into


def test_a_foreign_zarr_store_is_not_taken_for_a_cgstore_store(zs):
    _edit(zs / "zarr.json", lambda d: d["attributes"].pop("cgstore_version"))
    with pytest.raises(StoreError, match=re.escape(f"{zs}: a Zarr store but not a cgstore store")):
        _open(zs)
    with pytest.raises(StoreError, match="not a cgstore store; pass --force to replace it"):
        store.write_dataset(zs, "gaze/other", samples.sample_gaze())


def test_a_newer_dataset_version_is_refused_naming_the_group(zs):
    _edit(zs / "gaze/walk/zarr.json", lambda d: d["attributes"].update(cgstore_version=7))
    with pytest.raises(SchemaError) as err:
        _open(zs)
    text = _one_line(err)
    assert text.startswith(f"{zs}:/gaze/walk: ") and "cgstore_version is 7, newer than" in text
    with pytest.raises(SchemaError, match="cgstore_version is 7"):
        inspect.validate_store(zs)


def test_a_missing_chunk_is_refused_not_filled(zs):
    (zs / "particles/cube/temperature/c/1/0").unlink()  # frames 4-5 of 6: one chunk
    with pytest.raises(StoreError) as err:
        _open(zs, "particles/cube")
    assert _one_line(err) == (
        f"{zs}:/particles/cube: variable 'temperature': chunk c/1/0 is missing (the store is "
        "incomplete: an interrupted copy or a deleted object); rewrite the dataset"
    )
    with pytest.raises(SchemaError) as err:
        inspect.validate_store(zs)
    assert f"{zs}:/particles/cube: variable 'temperature': chunk c/1/0 missing (of 2)" in str(
        err.value
    )
    # plain zarr would have given the fill value (0) here, silently
    assert float(xr.open_zarr(zs, group="particles/cube").temperature[5].min()) == 0.0


def test_a_codec_that_is_not_installed_is_named(zs):
    def unknown(doc):
        doc["codecs"][-1] = {"name": "fancy_lz9", "configuration": {"level": 3}}

    _edit(zs / "gaze/walk/head_pitch/zarr.json", unknown)
    with pytest.raises(FormatError) as err:
        _open(zs)
    text = _one_line(err)
    assert text.startswith(
        f"{zs}:/gaze/walk: variable 'head_pitch': uses a codec that is not installed"
    )
    assert "fancy_lz9" in text
    with pytest.raises(FormatError, match="head_pitch.*codec"):
        inspect.describe_store(zs)


def test_the_cli_prints_one_line_and_exits_1(zs, capsys):
    from cgstore.tools.cli import main

    (zs / "gaze/walk/head_pitch/c/0").unlink()
    assert main(["convert", str(zs), str(zs.with_name("out.h5"))]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "variable 'head_pitch': chunk c/0 is missing" in err
    assert not zs.with_name("out.h5").exists()

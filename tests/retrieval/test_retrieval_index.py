"""Index building: labels from folders or CSV, checksums, parameters, resume, unreadable images."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace

import numpy as np
import pytest
import xarray as xr
from cgstore.formats.errors import StoreError
from cgstore.retrieval.describe import Parameters
from cgstore.retrieval.index import build_index, find_images, read_index
from retrieval_trees import make_tree, pacs_files


def test_index_contents(tiny_index, tiny_params):
    tree, out = tiny_index
    params, a = read_index(out)
    assert params == tiny_params
    n = 12
    assert a["gist"].shape == (n, 64, 4, 8)
    assert a["nhog"].shape == (n, 625, 31) and a["fhog"].shape == (n, 625, 31)
    assert a["spsift"].shape == (n, 12 * 21)
    assert a["weights"].shape == (n, 64 + 625)
    assert a["vocabulary"].shape == (12, 128)
    assert sorted(set(a["domain"])) == ["photo", "sketch"]
    assert sorted(set(a["label"])) == ["dog", "house"]
    for src, digest, lab, dom in zip(
        a["source"], a["checksum"], a["label"], a["domain"], strict=True
    ):
        with open(src, "rb") as fh:
            assert hashlib.sha256(fh.read()).hexdigest() == digest
        assert src.split("/")[-3:-1] == [dom, lab]
    np.testing.assert_allclose(a["spsift"].sum(1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(a["nhog"].reshape(n, -1).mean(1), 0.0, atol=1e-6)
    assert a["weights"].min() >= 0 and a["weights"].max() <= 1


def test_index_opens_in_plain_xarray_and_records_parameters(tiny_index):
    _, out = tiny_index
    ds = xr.open_dataset(out, group="descriptors", engine="h5netcdf")
    try:
        doc = json.loads(ds.attrs["parameters"])
        assert doc["thresholds"] == {"spsift": 0.2, "gist": 0.0, "nhog": 0.3, "fhog": 0.3}
        assert doc["weight_layout"]["hog"] == {"offset": 64, "grid": 25, "region": [0, 200, 0, 200]}
        assert doc["gist_boundary_extension"] == 32 and doc["sift_step"] == 8
        assert int(ds.attrs["image_size"]) == 200
        assert ds.nhog.dims == ("image", "hog_cell", "hog_bin")
    finally:
        ds.close()
    ds = xr.open_dataset(out, group="descriptors", engine="cgstore")
    assert ds.attrs["cgstore_kind"] == "descriptors"
    ds.close()


def test_resume_skips_indexed_images_and_adds_new_ones(tmp_path, tiny_params):
    tree = make_tree(tmp_path / "tree", domains=("photo",), labels=("dog",), n=3)
    params = replace(tiny_params, descriptors=("spsift", "nhog"), vocab_images=3)
    out = tmp_path / "ix.h5"
    first = build_index([tree], out, params=params, workers=1)
    assert (first.new, first.skipped) == (3, 0)
    _, before = read_index(out)
    again = build_index([tree], out, params=params, workers=1)
    assert (again.new, again.skipped, again.indexed) == (0, 3, 3)
    extra = pacs_files("sketch", "dog", 1)[0]
    (tree / "sketch" / "dog").mkdir(parents=True)
    (tree / "sketch" / "dog" / extra.name).symlink_to(extra)
    grown = build_index([tree], out, params=params, workers=1)
    assert (grown.new, grown.skipped, grown.indexed) == (1, 3, 4)
    _, after = read_index(out)
    np.testing.assert_array_equal(after["vocabulary"], before["vocabulary"])
    np.testing.assert_array_equal(after["nhog"][:3], before["nhog"])
    assert after["domain"][3] == "sketch"
    with pytest.raises(StoreError, match="built with other parameters; pass --force"):
        build_index([tree], out, params=replace(params, words=5), workers=1)


def test_unreadable_images_are_reported_and_skipped(tmp_path, tiny_params):
    tree = make_tree(tmp_path / "tree", domains=("photo",), labels=("dog",), n=2)
    (tree / "photo" / "dog" / "broken.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    (tree / "photo" / "dog" / "empty.png").write_bytes(b"")
    params = replace(tiny_params, descriptors=("gist",))
    report = build_index([tree], tmp_path / "ix.h5", params=params, workers=1)
    assert report.indexed == 2 and report.new == 2
    reasons = dict(report.failed)
    assert set(reasons) == {
        str((tree / "photo/dog/broken.jpg").resolve()),
        str((tree / "photo/dog/empty.png").resolve()),
    }
    assert "not a decodable image" in reasons[str((tree / "photo/dog/broken.jpg").resolve())]
    assert "empty file" in reasons[str((tree / "photo/dog/empty.png").resolve())]


def test_a_folder_without_images_is_an_error(tmp_path, tiny_params):
    (tmp_path / "d" / "c").mkdir(parents=True)
    (tmp_path / "d" / "c" / "notes.txt").write_text("not an image")
    with pytest.raises(StoreError, match=r"found no image files under .*d: expected .*\.jpg"):
        build_index([tmp_path / "d"], tmp_path / "ix.h5", params=tiny_params, workers=1)


def test_nothing_readable_is_an_error(tmp_path, tiny_params):
    (tmp_path / "d" / "c").mkdir(parents=True)
    (tmp_path / "d" / "c" / "x.png").write_bytes(b"junk")
    with pytest.raises(StoreError, match="no readable image"):
        build_index([tmp_path / "d"], tmp_path / "ix.h5", params=tiny_params, workers=1)


def test_labels_from_csv_and_distractors(tmp_path):
    tree = make_tree(tmp_path / "tree", domains=("photo",), labels=("dog",), n=2)
    files = sorted((tree / "photo" / "dog").iterdir())
    csv = tmp_path / "labels.csv"
    csv.write_text(f"path,label,domain\n{files[0].relative_to(tmp_path)},wolf,drawing\n")
    dis = make_tree(tmp_path / "noise", domains=("art_painting",), labels=("giraffe",), n=1)
    recs = find_images([tree], labels_csv=csv, distractors=[dis])
    by = {r.path.name: r for r in recs}
    assert (by[files[0].name].label, by[files[0].name].domain) == ("wolf", "drawing")
    assert (by[files[1].name].label, by[files[1].name].domain) == ("dog", "photo")
    assert [r.label for r in recs if r.domain == "distractor"] == [""] and len(recs) == 3
    with pytest.raises(StoreError, match="no such file or folder"):
        find_images([tmp_path / "missing"])
    bad = tmp_path / "bad.csv"
    bad.write_text("file,class\n")
    with pytest.raises(Exception, match="expected CSV columns path,label"):
        find_images([tree], labels_csv=bad)


def test_parallel_build_equals_in_process_build(tmp_path, tiny_params):
    tree = make_tree(tmp_path / "tree", domains=("sketch",), labels=("house",), n=3)
    params = replace(tiny_params, descriptors=("spsift", "nhog"), vocab_images=3)
    a_out, b_out = tmp_path / "a.h5", tmp_path / "b.h5"
    build_index([tree], a_out, params=params, workers=1)
    rep = build_index([tree], b_out, params=params, workers=2)
    assert rep.indexed == 3
    _, a = read_index(a_out)
    _, b = read_index(b_out)
    for k in ("nhog", "spsift", "weights", "vocabulary", "checksum"):
        np.testing.assert_array_equal(a[k], b[k])


def test_float16_storage(tmp_path, tiny_params):
    tree = make_tree(tmp_path / "tree", domains=("photo",), labels=("house",), n=1)
    params = replace(tiny_params, descriptors=("nhog",), dtype="float16")
    build_index([tree], tmp_path / "h.h5", params=params, workers=1)
    _, a = read_index(tmp_path / "h.h5")
    assert a["nhog"].dtype == np.float16


def test_bad_parameters():
    with pytest.raises(Exception, match="unknown descriptor"):
        Parameters(descriptors=("sift",))
    with pytest.raises(Exception, match="float32 or float16"):
        Parameters(dtype="float64")


def test_an_index_written_before_the_faithful_defaults_reads_back_as_built():
    """Parameters without hog_grid / gist_grey / gbvs_release are the old conventions."""
    old = Parameters().to_json()
    for key in ("hog_grid", "gist_grey", "gist_rescale", "gbvs_release"):
        old.pop(key)
    p = Parameters.from_json(old)
    assert (p.hog_grid, p.gist_grey, p.gist_rescale, p.gbvs_release) == (
        "voc",
        "luminance",
        False,
        False,
    )
    assert p.weight_layout()["hog"]["grid"] == 23
    new = Parameters.from_json(Parameters().to_json())
    assert (new.hog_grid, new.gist_grey, new.gbvs_release) == ("vlfeat", "mean", True)
    assert new.weight_layout()["hog"]["grid"] == 25

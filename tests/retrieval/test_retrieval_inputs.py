"""Inputs: EXIF orientation, images without structure, the query itself in its results."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from cgstore.formats.errors import FormatError
from cgstore.retrieval.imageio import apply_orientation, exif_orientation, read_image
from cgstore.retrieval.index import build_index, read_index
from cgstore.retrieval.query import query_image
from cgstore.tools.cli import main
from PIL import Image, ImageOps
from retrieval_trees import make_tree


def _save_with_orientation(path, rgb, orientation, **kw):
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.fromarray(rgb).save(path, exif=exif, **kw)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_every_exif_orientation_equals_pillow(tmp_path, orientation):
    rgb = np.random.default_rng(orientation).integers(0, 256, (5, 9, 3), dtype=np.uint8)
    path = tmp_path / f"o{orientation}.png"  # lossless: pixels compare exactly
    _save_with_orientation(path, rgb, orientation)
    assert exif_orientation(path) == orientation
    with Image.open(path) as im:
        ref = np.asarray(ImageOps.exif_transpose(im).convert("RGB"))
    got = read_image(path)
    assert got.shape == ref.shape and np.array_equal(got, ref)
    assert np.array_equal(apply_orientation(rgb, orientation), ref)


def test_a_rotated_exif_tagged_copy_finds_its_photo(tiny_index, tmp_path):
    tree, out = tiny_index
    photo = sorted((tree / "photo" / "house").iterdir())[0]
    upright = read_image(photo)
    # the camera stored it turned 90 deg counter-clockwise and tagged "rotate 90 cw to view"
    rotated = tmp_path / "rotated.jpg"
    _save_with_orientation(rotated, np.ascontiguousarray(np.rot90(upright, 1)), 6, quality=95)
    assert np.abs(read_image(rotated).astype(int) - upright).mean() < 4
    res = query_image(out, rotated, descriptor="nhog", k=5)
    assert str(photo.resolve()) == res.sources[0]
    assert not any(res.is_self)  # another file: not the query itself


def _odd_images(root):
    import cv2

    d = root / "photo" / "dog"
    d.mkdir(parents=True)
    cv2.imwrite(str(d / "black.png"), np.zeros((64, 64, 3), np.uint8))
    cv2.imwrite(str(d / "grey.png"), np.full((40, 30, 3), 128, np.uint8))
    cv2.imwrite(str(d / "dot.png"), np.full((1, 1, 3), 200, np.uint8))
    return {"black.png": "constant", "grey.png": "constant", "dot.png": "tiny"}


def test_images_without_structure_are_marked_or_refused(tmp_path, tiny_params):
    tree = make_tree(tmp_path / "tree", domains=("photo",), labels=("dog",), n=2)
    expected = _odd_images(tmp_path / "odd")
    params = replace(tiny_params, descriptors=("nhog",))
    out = tmp_path / "ix.h5"
    report = build_index([tree, tmp_path / "odd"], out, params=params, workers=1)
    assert report.indexed == 5 and not report.failed
    assert {p.rsplit("/", 1)[1]: r for p, r in report.no_structure} == expected
    _, a = read_index(out)
    marks = {s.rsplit("/", 1)[1]: m for s, m in zip(a["source"], a["structure"], strict=True)}
    assert {k: v for k, v in marks.items() if v} == expected
    assert sum(not v for v in marks.values()) == 2
    with pytest.raises(FormatError, match=r"black.png: constant image, nothing to describe"):
        build_index([tmp_path / "odd"], tmp_path / "s.h5", params=params, workers=1, strict=True)
    black = tmp_path / "odd" / "photo" / "dog" / "black.png"
    assert query_image(out, black).structure == "constant"
    with pytest.raises(FormatError, match="constant image"):
        query_image(out, black, strict=True)


def test_cli_warns_refuses_and_excludes_self(tmp_path, capsys):
    tree = make_tree(tmp_path / "tree", domains=("photo",), labels=("dog",), n=2)
    _odd_images(tmp_path / "odd")
    out = tmp_path / "ix.h5"
    base = ["index", "build", str(tree), str(tmp_path / "odd")]
    opts = ["--descriptors", "nhog", "--saliency", "spectral", "--workers", "1"]
    assert main([*base, str(out), *opts]) == 0
    cap = capsys.readouterr()
    assert "3 without structure" in cap.out
    assert cap.err.count("no structure to describe") == 3
    assert main([*base, str(tmp_path / "s.h5"), *opts, "--strict"]) == 1
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main([*base, str(tmp_path / "j.h5"), *opts, "--json", "--hog-grid", "voc"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["indexed"] == 5 and len(doc["no_structure"]) == 3
    assert read_index(tmp_path / "j.h5")[1]["nhog"].shape[1] == 23 * 23
    assert read_index(out)[1]["nhog"].shape[1] == 25 * 25

    black = tmp_path / "odd" / "photo" / "dog" / "black.png"
    assert main(["index", "query", str(out), str(black), "-k", "2"]) == 0
    assert "ranking is arbitrary" in capsys.readouterr().err
    assert main(["index", "query", str(out), str(black), "--strict"]) == 1
    capsys.readouterr()

    me = sorted((tree / "photo" / "dog").iterdir())[0]
    assert main(["index", "query", str(out), str(me), "-k", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["results"][0]["is_query"] and doc["results"][0]["source"] == str(me.resolve())
    assert sum(r["is_query"] for r in doc["results"]) == 1
    assert main(["index", "query", str(out), str(me), "-k", "3", "--json", "--exclude-self"]) == 0
    ex = json.loads(capsys.readouterr().out)
    assert len(ex["results"]) == 3 and ex["excluded_self"] == 1
    assert not any(r["is_query"] for r in ex["results"])
    assert [r["source"] for r in ex["results"]][:2] == [r["source"] for r in doc["results"]][1:]
    assert main(["index", "query", str(out), str(me), "-k", "2", "--exclude-self"]) == 0
    text = capsys.readouterr().out
    assert "itself" not in text and "left out: --exclude-self" in text

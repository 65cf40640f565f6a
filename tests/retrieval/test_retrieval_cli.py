"""``cgstore index build|query|evaluate`` as a new user runs them (in-process CLI)."""

from __future__ import annotations

from cgstore.tools.cli import main
from retrieval_trees import make_tree


def test_build_query_evaluate(tmp_path, capsys):
    tree = make_tree(tmp_path / "pacs", domains=("photo", "sketch"), labels=("dog", "house"), n=1)
    out = tmp_path / "index.h5"
    assert (
        main(
            [
                "index",
                "build",
                str(tree),
                str(out),
                "--descriptors",
                "spsift,gist,nhog",
                "--saliency",
                "gbvs",
                "--words",
                "8",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    msg = capsys.readouterr().out
    assert "4 images indexed (4 new, 0 already there, 0 unreadable, 0 without structure)" in msg
    assert main(["index", "build", str(tree), str(out), "--words", "8", "--workers", "1"]) == 0
    msg = capsys.readouterr().out
    assert "(0 new, 4 already there, 0 unreadable, 0 without structure) in" in msg
    assert "nothing new to index" in msg

    query = sorted((tree / "sketch" / "house").iterdir())[0]
    html, png = tmp_path / "q.html", tmp_path / "q.png"
    assert (
        main(
            [
                "index",
                "query",
                str(out),
                str(query),
                "-k",
                "3",
                "--descriptor",
                "nhog",
                "--va",
                "--html",
                str(html),
                "--png",
                str(png),
            ]
        )
        == 0
    )
    lines = capsys.readouterr().out.splitlines()
    assert "canberra: distance, ascending" in lines[0]
    first = lines[1].split()
    assert first[0] == "1" and float(first[1]) == 0.0 and first[6] == str(query.resolve())
    assert lines[1].endswith("(the query image itself)")
    assert "itself" not in lines[2]
    assert len([ln for ln in lines if ln.strip()[:1].isdigit()]) == 3
    assert html.read_text().count("<img") == 5  # query, saliency, 3 results
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    assert (
        main(["index", "query", str(out), str(query), "-k", "2", "--descriptor", "spsift", "--va"])
        == 0
    )
    assert "intersection, descending" in capsys.readouterr().out

    assert main(["index", "evaluate", str(out), "--query-domain", "photo", "-k", "3,5"]) == 0
    table = capsys.readouterr().out
    assert "Queries: photo (2 images)" in table and "| VA-NHOG |" in table
    assert "P@3 | P@5 | AP@3 | AP@5" in table


def test_user_errors_are_one_line(tmp_path, capsys):
    assert main(["index", "evaluate", str(tmp_path / "missing.h5")]) == 1
    assert "no such file" in capsys.readouterr().err
    tree = make_tree(tmp_path / "pacs", domains=("photo",), labels=("dog",), n=1)
    out = tmp_path / "ix.h5"
    assert (
        main(
            [
                "index",
                "build",
                str(tree),
                str(out),
                "--descriptors",
                "nhog",
                "--saliency",
                "spectral",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["index", "evaluate", str(out), "-k", "ten"]) == 1
    assert "comma-separated integers" in capsys.readouterr().err
    assert main(["index", "query", str(out), str(tree), "--descriptor", "gist"]) == 1
    assert "holds no 'gist' descriptor" in capsys.readouterr().err
    assert main(["index", "build", str(out)]) == 1
    assert "OUT.h5" in capsys.readouterr().err


def test_query_sharded_on_a_cluster_equals_local(tmp_path, capsys, local_cluster):
    tree = make_tree(tmp_path / "pacs", domains=("photo", "sketch"), labels=("horse",), n=3)
    out = tmp_path / "ix.h5"
    assert (
        main(
            [
                "index",
                "build",
                str(tree),
                str(out),
                "--descriptors",
                "nhog",
                "--saliency",
                "spectral",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    capsys.readouterr()
    query = sorted((tree / "photo" / "horse").iterdir())[1]
    assert main(["index", "query", str(out), str(query), "-k", "4", "--va"]) == 0
    local = capsys.readouterr().out
    sharded = ["--scheduler", local_cluster.scheduler_address, "--shards", "3"]
    assert main(["index", "query", str(out), str(query), "-k", "4", "--va", *sharded]) == 0
    assert capsys.readouterr().out == local


def test_query_with_an_unreadable_image(tmp_path, capsys):
    tree = make_tree(tmp_path / "pacs", domains=("photo",), labels=("dog",), n=1)
    out = tmp_path / "ix.h5"
    assert (
        main(
            [
                "index",
                "build",
                str(tree),
                str(out),
                "--descriptors",
                "nhog",
                "--saliency",
                "spectral",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"GIF89a nonsense")
    capsys.readouterr()
    assert main(["index", "query", str(out), str(bad)]) == 1
    err = capsys.readouterr().err
    assert "bad.jpg: not a decodable image" in err and len(err.strip().splitlines()) == 1

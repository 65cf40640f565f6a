"""``cgstore btf`` in-process: generate, compress, decode, preview, and user errors."""

import json

import numpy as np
import pytest
from cgstore.formats import store
from cgstore.tools.cli import main


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    path = d / "g.h5"
    assert (
        main(
            [
                "btf",
                "generate",
                "wood",
                str(path),
                "--size",
                "6",
                "--sampling",
                "ubo2003",
                "--seed",
                "2",
            ]
        )
        == 0
    )
    return path


def test_generate_compress_decode_preview(tmp_path, generated, capsys):
    ds = store.open_dataset(generated, "btf/wood02")
    assert dict(ds.sizes) == {"light": 81, "view": 81, "channel": 3, "y": 6, "x": 6}
    out = tmp_path / "f.h5"
    capsys.readouterr()
    assert (
        main(
            [
                "btf",
                "compress",
                str(generated),
                str(out),
                "--ranks",
                "36,36,36",
                "--method",
                "merge",
                "--json",
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert [g["rank"] for g in report["groups"]] == [36, 36, 36]
    assert (
        main(
            [
                "btf",
                "compress",
                str(generated),
                str(out),
                "--ranks",
                "4",
                "--out-group",
                "btf_factors/k4",
                "--float32",
                "--tol",
                "1e-6",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "| logY | 4 |" in text and "wrote" in text
    dec = tmp_path / "d.h5"
    assert (
        main(
            [
                "btf",
                "decode",
                str(out),
                str(dec),
                "--group",
                "btf_factors/wood02",
                "--lights",
                "0,5,9",
                "--views",
                "2:6",
                "--region",
                "0,1,6,3",
            ]
        )
        == 0
    )
    decoded = store.open_dataset(dec)
    assert [str(c) for c in decoded["channel"].values] == ["R", "G", "B"]
    got = decoded.reflectance.values
    ref = ds.reflectance.values[[0, 5, 9]][:, 2:6, :, 1:4, :]
    assert got.shape == (3, 4, 3, 3, 6)
    np.testing.assert_allclose(got, ref, rtol=2e-3, atol=2e-3 * np.abs(ref).max())
    png = tmp_path / "p.png"
    assert (
        main(["btf", "preview", str(generated), str(png), "--pairs", "0-0,40-60", "--texel", "2,3"])
        == 0
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png2 = tmp_path / "q.png"
    assert main(["btf", "preview", str(out), str(png2), "--group", "btf_factors/k4"]) == 0
    import matplotlib.image

    assert matplotlib.image.imread(png2).shape[1] > 3 * 100


def test_user_errors(tmp_path, generated, capsys):
    assert main(["btf", "generate", "plastic", str(tmp_path / "x.h5"), "--size", "4"]) == 1
    assert "unknown material class 'plastic'" in capsys.readouterr().err
    assert main(["btf", "compress", str(generated), str(tmp_path / "y.h5"), "--ranks", "a"]) == 1
    assert "ranks must be integers" in capsys.readouterr().err
    assert (
        main(
            [
                "btf",
                "compress",
                str(generated),
                str(tmp_path / "y.h5"),
                "--scheduler",
                "tcp://127.0.0.1:9",
                "--connect-timeout",
                "1",
            ]
        )
        == 1
    )
    assert "no Dask scheduler answers" in capsys.readouterr().err
    assert main(["btf", "preview", str(generated), str(tmp_path / "z.png"), "--texel", "9,0"]) == 1
    assert "texel (9, 0) outside 6 x 6" in capsys.readouterr().err


def test_btf_help_lists_own_and_attached_commands(capsys):
    assert main(["btf", "--help"]) == 0
    out = capsys.readouterr().out
    for name in ("generate", "compress", "decode", "preview", "fit-basis"):
        assert name in out


def test_compress_defaults_are_the_api_defaults_and_the_read_plan_is_printed(
    tmp_path, generated, capsys, monkeypatch
):
    """The CLI's EM-PCA options without flags are empca's defaults; --float64 reaches the fit."""
    import inspect

    from cgstore.btfstore.factorize import compress, empca

    seen = []
    original = compress.fit_groups

    def spy(matrix, groups, ranks, method, **kw):
        seen.append(kw)
        return original(matrix, groups, ranks, method, **kw)

    monkeypatch.setattr(compress, "fit_groups", spy)
    defaults = inspect.signature(empca.empca_groups).parameters
    capsys.readouterr()
    assert main(["btf", "compress", str(generated), str(tmp_path / "a.h5"), "--ranks", "3"]) == 0
    text = capsys.readouterr().out
    assert seen[-1]["max_iter"] == defaults["max_iter"].default == 2
    assert seen[-1]["tol"] == defaults["tol"].default
    assert seen[-1]["compute_dtype"] == defaults["compute_dtype"].default == "float32"
    assert "read plan: aligned (blocks are chunk-aligned)" in text
    args = ["btf", "compress", str(generated), str(tmp_path / "b.h5"), "--ranks", "3"]
    assert main([*args, "--float64", "--json"]) == 0
    assert seen[-1]["compute_dtype"] == "float64"
    assert json.loads(capsys.readouterr().out)["read_plan"]["mode"] == "aligned"

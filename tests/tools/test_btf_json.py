"""``--json`` on the ``cgstore btf`` commands that report something, and the one ``--force``."""

from __future__ import annotations

import json

import h5py
import numpy as np
from cgstore.formats import store
from cgstore.tools.cli import main


def _json(capsys, args):
    assert main(args) == 0
    return json.loads(capsys.readouterr().out)


def test_generate_and_preview_report_json_and_force_keeps_other_groups(tmp_path, capsys):
    out = tmp_path / "g.h5"
    gen = ["btf", "generate", "wood", str(out), "--size", "4", "--sampling", "ubo2003"]
    info = _json(capsys, [*gen, "--json"])
    assert info == {
        "output": str(out),
        "group": "/btf/wood00",
        "class": "wood",
        "lights": 81,
        "views": 81,
        "size": [4, 4],
        "seed": 0,
    }
    _json(capsys, [*gen, "--seed", "1", "--json"])  # a second group in the same store
    with h5py.File(out) as f:
        first = f["btf/wood00/reflectance"][()]
    assert main(gen) == 1  # the group exists: refused, naming --force
    assert "btf/wood00: group already exists; pass --force" in capsys.readouterr().err
    assert main([*gen, "--size", "4", "--force"]) == 0
    capsys.readouterr()
    assert [d.group for d in store.list_datasets(out)] == ["/btf/wood00", "/btf/wood01"]
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["btf/wood00/reflectance"][()], first)  # same seed
    png = tmp_path / "p.png"
    args = ["btf", "preview", str(out), str(png), "--group", "btf/wood01", "--json"]
    args += ["--pairs", "0-0", "--texel", "1,2"]
    assert _json(capsys, args) == {"output": str(png), "pairs": [[0, 0]], "texel": [1, 2]}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""Enlargement of a stored factor BTF: a Bonn DFMF (the project's writer) -> convert -> enlarge.

Runs README's enlargement example verbatim and checks that no read decodes the
whole BTF, and that the result equals enlarging the fully decoded BTF.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import h5py
import numpy as np
import pytest

README = Path(__file__).resolve().parents[3] / "README.md"


def _readme_commands() -> list[str]:
    text = README.read_text(encoding="utf-8")
    block = re.search(r"<!-- enlarge-example:.*?-->\n```bash\n(.*?)```", text, flags=re.S)
    assert block, "README lost its enlargement example"
    return [line.split("  #")[0].strip() for line in block.group(1).splitlines() if line.strip()]


@pytest.fixture(scope="module")
def dfmf(wood_store, tmp_path_factory) -> Path:
    """wood.btf: the stored wood BTF as DFMF (per-channel full-rank SVD in log Y, U/Y, V/Y)."""
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.readers.ubo2014 import write_ubo2014
    from cgstore.formats.schemas import btf_factors

    with h5py.File(wood_store) as f:
        g = f["btf/wood"]
        refl = np.asarray(g["reflectance"][...], np.float64)
        angles = [
            np.asarray(g[v][...]) for v in ("light_theta", "light_phi", "view_theta", "view_phi")
        ]
    model = get_color_model("yuv_log")
    coded = model.encode(refl, axis=2)
    nl, nv, _, h, w = coded.shape
    k = nl * nv
    U, S, V = np.zeros((3, k, k)), np.zeros((3, k)), np.zeros((3, k, h, w))
    for c in range(3):
        u, s, vt = np.linalg.svd(coded[:, :, c].reshape(k, h * w), full_matrices=False)
        U[c], S[c], V[c] = u, s, vt.reshape(k, h, w)
    ds = btf_factors.from_numpy(
        U.astype(np.float32),
        S,
        V.astype(np.float32),
        *angles,
        color_space=model.color_space,
        color_model=model.config(),
        sampling="dome1 subset",
    )
    path = tmp_path_factory.mktemp("dfmf") / "wood.btf"
    write_ubo2014(path, {"x": ds})
    return path


def test_readme_example_enlarges_a_converted_dfmf_without_a_full_decode(
    dfmf, tmp_path, monkeypatch, capsys
):
    import shutil

    from cgstore.formats import btf_decode
    from cgstore.tools.cli import main

    shutil.copy(dfmf, tmp_path / "wood.btf")
    monkeypatch.chdir(tmp_path)
    reads: list[tuple[int, int, tuple]] = []
    real = btf_decode.decode_factors

    def spy(path, group, lights=None, views=None, region=None, *a, **kw):
        out = real(path, group, lights, views, region, *a, **kw)
        reads.append((out.shape[0] * out.shape[1], out.shape[3] * out.shape[4], region))
        return out

    monkeypatch.setattr(btf_decode, "decode_factors", spy)
    commands = _readme_commands()
    assert [c.split()[:3] for c in commands] == [
        ["cgstore", "convert", "wood.btf"],
        ["cgstore", "btf", "enlarge"],
        ["cgstore", "btf", "decode"],
    ]
    outputs = []
    for line in commands:
        capsys.readouterr()
        assert main(shlex.split(line)[1:]) == 0, line
        outputs.append(capsys.readouterr().out)
    with h5py.File("wood.h5") as f:
        assert f["btf/wood"].attrs["cgstore_kind"] == "btf_factors"  # converted, not decoded
    summary = json.loads(outputs[1])
    mem = summary["memory"]
    assert mem["source_kind"] == "btf_factors"
    assert mem["decoded_bytes"] == 4 * 64 * 3 * 16 * 32
    # every enlargement read is a region: no read covers all 64 directions of all 512 texels
    enlarge_reads = reads[: mem["read_blocks"]]
    assert enlarge_reads and all(r[2] is not None for r in enlarge_reads)
    assert max(d * t for d, t, _ in enlarge_reads) <= 64 * 256  # at most the sample region
    assert mem["largest_read_bytes"] <= 8 * 3 * 64 * 256 and mem["peak_rss_bytes"] > 0
    with h5py.File("top.h5") as f:
        (top,) = [g for g in f["btf"].values()]
        assert top["reflectance"].shape == (1, 1, 3, 16, 16)
    # the method sees the same inputs as from the fully decoded BTF (the rest is the same
    # code; its discrete matches may flip on float32 rounding, so results are not compared)
    from cgstore.btfstore.enlarge.inputs import prepare_inputs

    monkeypatch.setattr(btf_decode, "decode_factors", real)
    assert main(["btf", "decode", "wood.h5", "full.h5"]) == 0
    kw = dict(constraints="random10", target_region="16,0,16,16", rank=16, work_dir=tmp_path)
    via_factors = prepare_inputs("wood.h5", None, "0,0,16,16", **kw)
    via_decoded = prepare_inputs("full.h5", None, "0,0,16,16", **kw)
    np.testing.assert_allclose(via_factors.sample.S, via_decoded.sample.S, rtol=1e-6)
    P = via_factors.sample.U @ via_factors.sample.U.T @ via_decoded.sample.U
    assert np.linalg.norm(P - via_decoded.sample.U) < 1e-4 * np.linalg.norm(P)
    np.testing.assert_allclose(
        via_factors.constraints.images, via_decoded.constraints.images, atol=1e-5
    )
    np.testing.assert_allclose(
        via_factors.constraints.sample_images, via_decoded.constraints.sample_images, atol=1e-5
    )
    assert summary["final"] == "synthesis" and summary["options"]["statistics"] == "full"


def test_crop_tiles_a_row_larger_than_the_block_budget(dfmf, tmp_path):
    """With a budget below one texel row of every direction, the crop reads column tiles."""
    from cgstore.btfstore.enlarge.inputs import crop_btf
    from cgstore.btfstore.enlarge.source import BTFSource, measure_reads
    from cgstore.tools.cli import main

    assert main(["convert", str(dfmf), str(tmp_path / "w.h5")]) == 0
    src = BTFSource.open(tmp_path / "w.h5", None)
    row = 8 * 64 * 3 * 16  # one texel row of the 16-wide region, all directions, float64
    with measure_reads() as meter:
        crop_btf(tmp_path / "w.h5", None, "3,2,16,5", tmp_path / "c.h5", max_block_bytes=row)
    assert meter.largest_bytes <= row // 3 + 8 * 64 * 3 and meter.blocks > 5
    with h5py.File(tmp_path / "c.h5") as f:
        got = np.asarray(f["btf/sample"]["reflectance"][...], np.float64)
    np.testing.assert_allclose(got, src.read(slice(2, 7), slice(3, 19)), rtol=1e-6, atol=1e-7)


def test_a_coded_btf_is_read_decoded_and_other_kinds_are_refused(wood_store, tmp_path):
    from cgstore.btfstore.enlarge.inputs import prepare_inputs
    from cgstore.btfstore.enlarge.source import BTFSource
    from cgstore.formats import store
    from cgstore.formats.color_models import get_color_model
    from cgstore.formats.errors import ParameterError
    from cgstore.formats.schemas import btf, particles

    with h5py.File(wood_store) as f:
        g = f["btf/wood"]
        refl = np.asarray(g["reflectance"][...], np.float64)
        angles = [
            np.asarray(g[v][...]) for v in ("light_theta", "light_phi", "view_theta", "view_phi")
        ]
    model = get_color_model("yuv_log")
    coded = btf.from_numpy(
        model.encode(refl, axis=2).astype(np.float32),
        *angles,
        channel=["logY", "U/Y", "V/Y"],
        color_space="yuv_log",
        color_model=json.dumps(model.config()),
    )
    path = tmp_path / "coded.h5"
    store.write_datasets(path, {"btf/coded": coded})
    src = BTFSource.open(path, None)
    assert src.channel == ["R", "G", "B"]
    got = src.read(slice(2, 5), slice(3, 9), lights=[1, 4], views=[0])
    np.testing.assert_allclose(got, refl[[1, 4]][:, [0], :, 2:5, 3:9], rtol=2e-5, atol=1e-6)
    inp = prepare_inputs(
        path, None, "0,0,16,16", target_region="16,0,16,16", rank=8, work_dir=tmp_path
    )
    assert inp.sample.S.size == 8
    z3, z2, z1 = np.zeros((1, 2, 3), np.float32), np.zeros((1, 2), np.float32), np.ones(2)
    other = particles.from_numpy(
        np.zeros(1),
        z3,
        z3,
        z2,
        z2,
        np.zeros((1, 2), np.int8),
        z1,
        z1,
        z1,
        smoothing_radius_force_m=0.1,
        smoothing_radius_heat_m=0.1,
        time_step_s=0.01,
    )
    store.write_datasets(tmp_path / "p.h5", {"particles/p": other})
    with pytest.raises(ParameterError, match=r"p.h5:/particles/p: is a 'particles' dataset"):
        BTFSource.open(tmp_path / "p.h5", None)

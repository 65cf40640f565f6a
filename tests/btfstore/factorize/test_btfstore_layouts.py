"""Any stored layout reads the same matrix, each chunk once per pass (bands) or via one rechunk."""

import os

import numpy as np
import pytest
from btfstore_fixtures import decaying_matrix, optimum, relative_error
from cgstore.btfstore.factorize.compress import compress_btf
from cgstore.btfstore.factorize.empca import empca
from cgstore.btfstore.factorize.matrix import BTFMatrix, prepared
from cgstore.btfstore.factorize.merge import (
    gram_fit,
    gram_merge,
    merged_svd,
    orthonormality_error,
)
from cgstore.formats import store
from cgstore.formats.layout import plan_reads, rechunk_to_scratch
from cgstore.formats.schemas import btf

SHAPE = (5, 4, 3, 16, 12)  # 60 rows x 192 texels
LAYOUTS = {
    "image-major": {"light": 1, "view": 1, "y": 16, "x": 12},
    "abrdf-major": {"light": 5, "view": 4, "y": 1, "x": 1},
    "texel-major": {"light": 5, "view": 4, "y": 4, "x": 12},
}


def _write(path, refl, chunks):
    nl, nv = refl.shape[:2]
    ds = btf.from_numpy(
        refl, np.linspace(0, 1, nl), np.zeros(nl), np.linspace(0, 1, nv), np.zeros(nv)
    )
    with store.create(path, overwrite=True) as st:
        st.write_dataset("btf/m", ds, chunks=chunks)
    return path


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    folder = tmp_path_factory.mktemp("layouts")
    B = decaying_matrix(60, 192, decay=0.85, seed=3) + 2.0  # positive, like reflectance
    refl = B.reshape(SHAPE).astype(np.float32)
    paths = {name: _write(folder / f"{name}.h5", refl, ch) for name, ch in LAYOUTS.items()}
    return paths, refl.reshape(60, 192).astype(np.float64)


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_every_layout_and_read_mode_gives_the_stored_blocks(stored, layout, tmp_path):
    paths, B = stored
    m = BTFMatrix(paths[layout], "btf/m", rows_per_block=3)  # blocks cut across the chunks
    scratch = rechunk_to_scratch(m.path, m.group, m.variable, "y", tmp_path / "s.npy")
    assert scratch["dims"] == ["y", "light", "view", "channel", "x"]
    for view in (m, m.with_(band_bytes=0), m.with_(scratch=scratch["path"])):
        for y0, y1 in m.block_ranges():
            c0, c1 = m.column_range(y0, y1)
            np.testing.assert_array_equal(view.read(y0, y1), B[:, c0:c1])


def test_bands_read_each_chunk_once_per_pass(stored, monkeypatch):
    """Image-major, 1-row blocks: every stored read is one whole chunk row, once per pass."""
    paths, B = stored
    reads = []
    original = BTFMatrix._slab

    def counting(self, y0, y1):
        reads.append((y0, y1))
        return original(self, y0, y1)

    monkeypatch.setattr(BTFMatrix, "_slab", counting)
    m = BTFMatrix(paths["image-major"], "btf/m", rows_per_block=1)
    res = merged_svd(m, 6, block_texels=None)
    assert res.read_plan["mode"] == "bands"
    assert reads == [(0, 16)]  # the one pass reads one band
    assert relative_error(B, res.U) <= optimum(B, 6) * 1.005
    reads.clear()
    direct = m.with_(band_bytes=0)
    for y0, y1 in direct.block_ranges():
        direct.read(y0, y1)
    assert len(reads) == 16  # without bands: every block decompresses every image chunk again


def test_cost_model_picks_the_scratch_copy_for_many_passes_and_tiny_chunks(stored):
    paths, B = stored
    m = BTFMatrix(paths["abrdf-major"], "btf/m", rows_per_block=4)
    plan = plan_reads(
        m.shape5, m.chunks, 4, 3, m.block_ranges(), passes=10, compressed=m.compressed
    )
    assert plan.mode == "scratch" and plan.costs["scratch"] < plan.costs["aligned"]
    one = plan_reads(m.shape5, m.chunks, 4, 3, m.block_ranges(), passes=1)
    assert one.mode == "aligned"  # one pass: a rechunk only adds a write
    none = plan_reads(m.shape5, m.chunks, 4, 3, m.block_ranges(), passes=10, scratch_bytes=0)
    assert none.mode == "aligned"  # no disk: read as stored


def test_prepared_rechunks_once_says_so_and_removes_the_copy(stored, tmp_path):
    paths, B = stored
    m = BTFMatrix(paths["abrdf-major"], "btf/m", rows_per_block=4)
    events = []
    with prepared(m, 10, scratch_dir=tmp_path, progress=events.append) as (pm, plan):
        assert plan.mode == "scratch" and pm.scratch and os.path.exists(pm.scratch)
        assert os.path.dirname(pm.scratch) == str(tmp_path)
        np.testing.assert_array_equal(pm.read(4, 8), B[:, 48:96])
    assert not os.path.exists(pm.scratch) and not os.listdir(tmp_path)
    assert str(events[0]).startswith("read plan: scratch (one rechunk of 192 chunks")
    res = empca(m, 6, cache_bytes=0, max_iter=8, tol=0, scratch_dir=tmp_path)
    assert res.read_plan["mode"] == "scratch" and not os.listdir(tmp_path)
    texel = BTFMatrix(paths["texel-major"], "btf/m", rows_per_block=4)
    ref = empca(texel, 6, cache_bytes=0, max_iter=8, tol=0, scratch_dir=tmp_path)
    np.testing.assert_allclose(res.S, ref.S, rtol=1e-12)  # the same data, however read


def test_compress_reports_the_read_plan(stored, tmp_path):
    paths, _ = stored
    report = compress_btf(paths["image-major"], None, tmp_path / "f.h5", ranks=3, method="merge")
    plan = report.as_dict()["read_plan"]
    # two passes (fit and V) over 1-row blocks of one-chunk images: the model's choice
    from cgstore.btfstore.factorize.merge import DEFAULT_OVERSAMPLE

    q = min(3 + DEFAULT_OVERSAMPLE, 5 * 4)  # capped by the 20 rows of a DFMF channel
    rows = -(-2 * q // 12)  # merge's leaves: 2 q texels in whole rows
    m = BTFMatrix(paths["image-major"], "btf/m", rows_per_block=rows)
    ref = plan_reads(m.shape5, m.chunks, 4, 3, m.block_ranges(), passes=2)
    assert plan["mode"] == ref.mode and plan["costs"] == pytest.approx(ref.costs)
    assert plan["mode"] in ("bands", "scratch") and plan["costs"]["direct"] > 5 * min(
        plan["costs"].values()
    )


def test_default_rows_per_block_is_chunk_aligned(stored):
    paths, _ = stored
    m = BTFMatrix(paths["texel-major"], "btf/m", max_bytes=60 * 12 * 4 * 6)  # 6 rows fit
    assert m.rows_per_block == 4  # rounded down to the 4-row chunks


# ----------------------------------------------------------------------- Gram-form merging


def test_gram_merge_is_exact_when_nothing_is_truncated():
    B = decaying_matrix(40, 30, decay=0.7, seed=2)
    model = gram_fit(B[:, :7], 30)
    for i in range(7, 30, 7):
        model = gram_merge(model, gram_fit(B[:, i : i + 7], 30), 30)
    # the Gram route: relative accuracy eps / (s / s_1)^2 (3e-5 for the smallest here)
    np.testing.assert_allclose(model.S, np.linalg.svd(B, compute_uv=False), rtol=1e-9, atol=1e-12)
    assert model.energy == pytest.approx(float(np.sum(B * B)), rel=1e-12)
    # centred: the mean and the scatter of all columns
    c = gram_fit(B[:, :10], 30, centred=True)
    for i in range(10, 30, 10):
        c = gram_merge(c, gram_fit(B[:, i : i + 10], 30, centred=True), 30)
    C = B - B.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(c.mean, B.mean(axis=1), atol=1e-14)
    np.testing.assert_allclose(c.S, np.linalg.svd(C, compute_uv=False)[: c.S.size], rtol=1e-8)


def test_gram_tree_matches_the_svd_form_and_stays_orthonormal(tmp_path):
    """Gram and QR/SVD forms are the same model; the drift over a 64-leaf tree is tiny."""
    from btfstore_fixtures import store_matrix

    B = decaying_matrix(300, 512, decay=0.97, seed=4)
    m, stored_B = store_matrix(tmp_path / "g.h5", B, (10, 10, 3, 64, 8), rows_per_block=1)
    gram = merged_svd(m, 20, block_texels=None)
    svd = merged_svd(m, 20, block_texels=None, form="svd")
    # (the Gram leaves multiply the float32 data in float32: U rounded to ~1e-8)
    np.testing.assert_allclose(gram.S, svd.S, rtol=1e-7)
    assert gram.relative_error == pytest.approx(svd.relative_error, rel=1e-7)
    assert orthonormality_error(gram.U) < 1e-12  # re-orthonormalised at the end
    assert relative_error(stored_B, gram.U) <= optimum(stored_B, 20) * 1.005
    # without the final step: the tree's own drift
    from cgstore.btfstore.factorize.distributed import _tree

    leaves = [gram_fit(stored_B[:, i : i + 8], 30) for i in range(0, 512, 8)]
    raw = _tree(leaves, lambda a, b: gram_merge(a, b, 30))
    assert orthonormality_error(raw.U) < 1e-9


def test_a_failed_rechunk_leaves_no_scratch_file(stored, tmp_path, monkeypatch):
    from cgstore.formats import blocks, layout

    paths, _ = stored
    original = blocks.iter_blocks
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError("disk gone")
        yield from original(*args, **kwargs)

    monkeypatch.setattr(blocks, "iter_blocks", failing)
    monkeypatch.setattr(layout, "RECHUNK_READ_BYTES", 1)  # one chunk a read: many reads
    target = tmp_path / "s.npy"
    with pytest.raises(OSError, match="disk gone"):
        rechunk_to_scratch(paths["image-major"], "btf/m", "reflectance", "y", target)
    assert not target.exists()

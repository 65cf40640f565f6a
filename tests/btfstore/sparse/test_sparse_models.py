"""Databases and per-cluster bases: per-material fits merged per cluster vs one numpy SVD."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.factorize.matrix import BTFMatrix
from cgstore.btfstore.sparse.linear_models import fit_cluster, read_model, write_model
from cgstore.btfstore.sparse.patches import PatchGrid, extract_patches
from cgstore.btfstore.synthesis.database import Database, MaterialEntry, scan
from cgstore.formats.errors import ParameterError


def _coded(entry, channel, model):
    return BTFMatrix(entry.path, entry.group, channels=(channel,), color_model=model.color_model)


def _cluster_matrix(members, c, model, p, stride=None):
    blocks = []
    for e in members:
        B = _coded(e, c, model).read(0, 8)
        if p > 1:
            B = extract_patches(B.reshape(-1, 8, 8), PatchGrid(8, 8, p, stride or p))
        blocks.append(B)
    return np.hstack(blocks)


def test_cluster_basis_equals_svd_of_the_concatenated_data(tiny_db, tiny_models):
    train, _ = tiny_db.split(1)
    members = train.cluster("leather")
    full = {  # per-material ranks that keep everything: the merge is then exact
        1: fit_cluster(members, patch_size=1, rank=40, material_ranks=[64]),
        3: tiny_models[3],
    }
    for p, model in full.items():
        assert model.training == [e.name for e in members]
        for c in range(3):
            D = _cluster_matrix(members, c, model, p)
            W, s, _ = np.linalg.svd(D, full_matrices=False)
            k = model.ranks[c]
            np.testing.assert_allclose(model.bases[c].S, s[:k], rtol=1e-8)
            U = model.basis(c)
            np.testing.assert_allclose(U.T @ U, np.eye(k), atol=1e-10)
            # the same subspace as the SVD's leading vectors
            cosines = np.linalg.svd(W[:, :k].T @ U, compute_uv=False)
            np.testing.assert_allclose(cosines, 1, atol=1e-6)


@pytest.mark.parametrize("rows_per_block", [None, 2])
def test_overlapping_training_patches_equal_the_svd_of_all_patches(tiny_db, rows_per_block):
    """fit_stride=1: every 3x3 patch (36 per 8x8 material), also over blocks of 2 patch rows."""
    train, _ = tiny_db.split(1)
    members = train.cluster("leather")
    model = fit_cluster(
        members,
        patch_size=3,
        fit_stride=1,
        rank=60,
        material_ranks=[36],
        rows_per_block=rows_per_block,  # 2: blocks of 2 patch-origin rows (overlapping by 2)
    )
    assert model.fit_stride == 1
    for c in range(3):
        D = _cluster_matrix(members, c, model, 3, stride=1)
        assert D.shape[1] == 2 * 36
        s = np.linalg.svd(D, compute_uv=False)
        np.testing.assert_allclose(model.bases[c].S, s[: model.ranks[c]], rtol=1e-8)
    with pytest.raises(ParameterError, match="fit stride 4"):
        fit_cluster(members, patch_size=3, fit_stride=4, rank=8, material_ranks=[4])


def test_truncated_per_material_fits_stay_near_the_optimum(tiny_db, tiny_models):
    train, _ = tiny_db.split(1)
    members = train.cluster("leather")
    model = tiny_models[1]  # 30 / 15 / 15 components per material, 40 per cluster
    for c in range(3):
        D = _cluster_matrix(members, c, model, 1)
        s = np.linalg.svd(D, compute_uv=False)
        k = model.ranks[c]
        best = np.sqrt(np.sum(s[k:] ** 2) / np.sum(s**2))
        U = model.basis(c)
        err = np.linalg.norm(D - U @ (U.T @ D)) / np.linalg.norm(D)
        assert best <= err <= 1.5 * best + 1e-3


def test_rank_is_capped_by_the_data(tiny_models):
    # 2 materials x (8 // 3)^2 = 4 non-overlapping patches -> at most 8 eigen-ABTFs
    assert tiny_models[3].ranks == [8, 8, 8]
    assert tiny_models[3].basis(0).shape == (100 * 9, 8)


def test_model_round_trip(tmp_path, tiny_models):
    model = tiny_models[3]
    groups = write_model(tmp_path / "b.h5", model)
    assert groups == [f"/btf_basis/leather/{n}" for n in ("logY", "U_Y", "V_Y")]
    back = read_model(tmp_path / "b.h5")
    assert back.patch_size == 3 and back.channels == model.channels
    assert back.fit_stride == 3  # the paper's non-overlapping training patches
    assert back.color_model == model.color_model and back.plan is None
    np.testing.assert_allclose(back.basis(1), model.basis(1), atol=1e-6)  # stored float32
    np.testing.assert_array_equal(back.light_theta, model.light_theta)
    import xarray as xr

    ds = xr.open_dataset(tmp_path / "b.h5", group="btf_basis/leather/logY", engine="h5netcdf")
    assert int(ds.attrs["patch_size"]) == 3 and ds.basis.shape == (900, 8)
    ds.close()


def test_database_scan_labels_and_split(tiny_db, tmp_path):
    db = scan([tiny_db.entries[0].path])
    assert db.classes() == ["leather", "wood"] and len(db) == 6
    train, test = db.split(1)
    assert len(train) == 4 and [e.label for e in test.entries] == ["leather", "wood"]
    with pytest.raises(ParameterError, match="no material of class 'metal'"):
        db.cluster("metal")
    with pytest.raises(ParameterError, match="leaves none to fit"):
        Database([MaterialEntry("a", "/b", "wood")]).split(1)


def test_unlabelled_materials_need_a_cluster(tmp_path, tiny_sampling):
    from cgstore.btfstore.synthesis.generator import write_generated

    path = tmp_path / "u.h5"
    write_generated(path, "btf/x", "wood", tiny_sampling, tiny_sampling, size=4)
    with pytest.raises(
        ParameterError,
        match=r"no class label \(no .material_class. attribute\); "
        r"pass default=NAME \(`--cluster NAME --unlabelled`\)",
    ):
        scan([path])
    assert scan([path], default="wood").classes() == ["wood"]


def test_mixed_samplings_are_refused(tmp_path, tiny_db):
    from cgstore.btfstore.sampling import dome1
    from cgstore.btfstore.synthesis.generator import write_generated

    other = dome1().subset([0, 1, 2])
    path = tmp_path / "o.h5"
    write_generated(path, "btf/o", "wood", other, other, size=8)
    entries = [tiny_db.entries[0], MaterialEntry(str(path), "/btf/o", "leather")]
    with pytest.raises(ParameterError, match="direction sampling differs"):
        fit_cluster(entries, rank=4, material_ranks=[2])


def test_fit_on_a_local_cluster_matches_in_process(tiny_db):
    from distributed import Client, LocalCluster

    members = tiny_db.split(1)[0].cluster("wood")
    a = fit_cluster(members, patch_size=3, rank=8, material_ranks=[4], rows_per_block=3)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False) as cluster:
        with Client(cluster) as client:
            b = fit_cluster(
                members,
                patch_size=3,
                rank=8,
                material_ranks=[4],
                rows_per_block=3,
                scheduler=client,
            )
    for ma, mb in zip(a.bases, b.bases, strict=True):
        np.testing.assert_allclose(mb.S, ma.S, rtol=1e-12)
        np.testing.assert_allclose(np.abs(mb.U.T @ ma.U).diagonal(), 1, atol=1e-8)

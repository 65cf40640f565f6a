"""Any stored BTF as a sparse-method input: ``btf_factors`` (converted Bonn DFMF) read per block."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.btfstore.sparse.linear_models import fit_cluster, read_model, write_model
from cgstore.btfstore.sparse.reconstruct import reconstruct, stored_measurement
from cgstore.btfstore.sparse.sampling_plans import plan_for_model
from cgstore.btfstore.sparse.sources import FactorMatrix, material_matrix, scan_materials
from cgstore.btfstore.synthesis.database import MaterialEntry
from cgstore.formats import store
from cgstore.formats.color_models import get_color_model
from cgstore.formats.errors import ParameterError
from cgstore.formats.factor_blocks import read_pairs, read_rows, stored_btf


def _by_hand(path, group):
    """The factors' product and colour decoding in plain numpy: (light, view, channel, y, x)."""
    import h5py

    with h5py.File(path) as f:
        g = f[group]
        U, S, V = (np.asarray(g[k][...], np.float64) for k in ("U", "S", "V"))
        ranks = g["rank"][...]
        nl, nv = g["light_theta"].shape[0], g["view_theta"].shape[0]
    coded = np.stack(
        [
            (U[c, :, : ranks[c]] * S[c, : ranks[c]]) @ V[c, : ranks[c]].reshape(ranks[c], -1)
            for c in range(3)
        ]
    )  # (3, nl * nv, ny * nx)
    ny, nx = V.shape[2:]
    return coded.reshape(3, nl, nv, ny, nx).transpose(1, 2, 0, 3, 4)


def test_factor_rows_equal_the_product_of_the_stored_factors(tiny_dfmf):
    (path, group), *_ = tiny_dfmf[0]
    info = stored_btf(path, group)
    assert info.kind == "btf_factors" and info.shape == (10, 10, 3, 8, 8)
    coded = _by_hand(path, group)
    yuv = get_color_model("yuv_log")
    # already in the requested coding: the factor product of the channels asked for
    got = read_rows(info, 2, 5, color_model=yuv.config(), channels=[0])
    np.testing.assert_allclose(got[:, :, 0], coded[:, :, 0, 2:5], rtol=1e-12, atol=1e-12)
    # linear values: decoded (the Bonn yuv_log decoding), equal to decode-then-encode
    linear = read_rows(info, 2, 5)
    np.testing.assert_allclose(linear, yuv.decode(coded[..., 2:5, :], axis=2), rtol=1e-10)
    # decode-then-encode agrees except where log Y lies below log(eps): a negative Y that
    # coding again clips; the direct product keeps the stored value
    ok = np.broadcast_to(coded[:, :, :1, 2:5] > np.log(2e-5), linear.shape)
    again = yuv.encode(linear, axis=2)
    np.testing.assert_allclose(again[ok], coded[..., 2:5, :][ok], rtol=1e-9, atol=1e-9)
    # (light, view) pairs: the same values as the full rows at those directions
    li, vi = np.array([3, 0, 3, 9]), np.array([1, 4, 0, 9])
    pairs = read_pairs(info, li, vi, 0, 8, color_model=yuv.config())
    np.testing.assert_allclose(pairs, coded[li, vi], rtol=1e-12, atol=1e-12)


def test_factor_matrix_blocks_match_the_decoded_btf(tiny_dfmf):
    factors, decoded = tiny_dfmf
    config = get_color_model("yuv_log").config()
    fm = material_matrix(*factors[0], channels=(1,), color_model=config)
    dm = material_matrix(*decoded[0], channels=(1,), color_model=config)
    assert isinstance(fm, FactorMatrix) and not isinstance(dm, FactorMatrix)
    assert fm.shape == dm.shape and fm.shape5 == dm.shape5
    fm = FactorMatrix(fm.path, fm.group, (1,), config, rows_per_block=3)
    assert fm.block_ranges() == [(0, 3), (3, 6), (6, 8)]
    # the decoded store holds float32 values, and coding them again clips where log Y lies
    # below log(eps) (negative decoded Y); the factor matrix keeps the stored values there
    ok = (_by_hand(*factors[0])[:, :, 0, 3:6] > np.log(2e-5)).reshape(100, -1)
    np.testing.assert_allclose(fm.read(3, 6)[ok], dm.read(3, 6)[ok], rtol=1e-6, atol=1e-6)


def test_fit_basis_on_factor_stores_equals_numpy_svds_of_their_coded_product(tiny_dfmf):
    factors, _ = tiny_dfmf
    model = fit_cluster(
        [MaterialEntry(p, g, "leather") for p, g in factors], rank=20, material_ranks=[8]
    )
    assert model.channels == ["logY", "U/Y", "V/Y"]
    coded = [_by_hand(p, g) for p, g in factors]
    for c, basis in enumerate(model.bases):
        # per material: truncated SVD (8); per cluster: SVD of the stacked U S (the merge)
        parts = []
        for x in coded:
            B = x[:, :, c].reshape(100, 64)
            u, s, _ = np.linalg.svd(B, full_matrices=False)
            parts.append(u[:, :8] * s[:8])
        u, s, _ = np.linalg.svd(np.hstack(parts), full_matrices=False)
        np.testing.assert_allclose(basis.S, s[:20], rtol=1e-7, atol=1e-9 * s[0])
        r = int(np.sum(s[:20] > 1e-9 * s[0]))  # U/Y, V/Y: 3 x 6 factor components
        assert r == (20 if c == 0 else 18)
        np.testing.assert_allclose(
            basis.U[:, :r] @ basis.U[:, :r].T, u[:, :r] @ u[:, :r].T, atol=1e-6
        )


def test_reconstruct_from_a_factor_store_measurement(tiny_dfmf, tmp_path):
    factors, _ = tiny_dfmf
    model = fit_cluster(
        [MaterialEntry(p, g, "leather") for p, g in factors[:2]], rank=12, material_ranks=[6]
    )
    model.plan = plan_for_model(model, 24, steps=100, seed=0)
    write_model(tmp_path / "b.h5", model)
    model = read_model(tmp_path / "b.h5")
    plan = model.plan
    meas = stored_measurement(*factors[2], model, plan)
    rep = reconstruct(model, meas, tmp_path / "f.h5", output="btf", decode=False)
    # reference: the coded images at the plan's directions, by hand, solved with lstsq
    coded = _by_hand(*factors[2])[plan.light, plan.view]  # (n_s, 3, y, x)
    ds = store.open_dataset(rep.output, rep.group)
    got = np.asarray(ds.reflectance.values, np.float64)
    ds.close()
    for c in range(3):
        U = model.basis(c)
        C = np.linalg.lstsq(U[plan.direction_index(model.n_view)], coded[:, c].reshape(24, -1))[0]
        want = (U @ C).reshape(10, 10, 8, 8)
        np.testing.assert_allclose(got[:, :, c], want, rtol=1e-4, atol=1e-4)


def test_unusable_inputs_name_the_command_that_makes_them_usable(tiny_dfmf, tmp_path):
    (path, _), *_ = tiny_dfmf[0]
    bonn = path.replace(".h5", ".btf")
    with pytest.raises(ParameterError, match=r"cgstore convert .*m0\.btf STORE\.h5"):
        scan_materials([bonn])
    with pytest.raises(ParameterError, match="add --unlabelled to fit it as a member of --cluster"):
        scan_materials([path], cluster="leather")
    assert scan_materials([path], cluster="leather", unlabelled=True).classes() == ["leather"]
    with pytest.raises(ParameterError, match=r"fit a basis with `cgstore btf fit-basis"):
        read_model(path)
    # a measurement must be a material: a Bonn file or a basis store say what to do
    factors, _ = tiny_dfmf
    model = fit_cluster([MaterialEntry(*factors[0], "leather")], rank=4, material_ranks=[4])
    model.plan = plan_for_model(model, 6, steps=5)
    write_model(tmp_path / "b.h5", model)
    with pytest.raises(ParameterError, match=r"m0\.btf: not a cgstore store; .*cgstore convert"):
        stored_measurement(bonn, None, model, model.plan)
    with pytest.raises(ParameterError, match="materials to `fit-basis` and to reconstruct's MEAS"):
        stored_measurement(tmp_path / "b.h5", None, model, model.plan)

"""Per-material EM-PCA merged per cluster and globally equals the SVD of the stacked materials."""

import numpy as np
import pytest
from cgstore.btfstore import basis, generator, sampling
from cgstore.formats import store
from cgstore.formats.color_models import get_color_model

DIRS = sampling.ubo2003().subset(range(0, 81, 4))


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    d = tmp_path_factory.mktemp("db")
    refs = {}
    for kind in ("wood", "leather", "stone", "metal"):
        path = d / f"{kind}.h5"
        generator.write_generated(path, f"btf/{kind}", kind, DIRS, DIRS, size=4, seed=1)
        refs[kind] = (path, f"btf/{kind}")
    return refs


def _coded(path, group, channel):
    rgb = store.open_dataset(path, group).reflectance.values.astype(np.float64)
    return get_color_model("yuv_log").encode(rgb, axis=2)[:, :, channel].reshape(441, 16)


def test_cluster_and_global_merge_equal_stacked_svd(tmp_path, database):
    clusters = {
        "smooth": [database["wood"], database["leather"]],
        "rough": [database["stone"], database["metal"]],
    }
    result = basis.fit_database(
        clusters, ranks=(16, 16, 16), global_rank=64, tol=1e-12, max_iter=300
    )
    for c, name in enumerate(result.channels):
        for cluster, refs in clusters.items():
            stacked = np.hstack([_coded(p, g, c) for p, g in refs])
            s = np.linalg.svd(stacked, compute_uv=False)
            np.testing.assert_allclose(
                result.clusters[name][cluster].S, s, rtol=1e-6, atol=1e-9 * s[0]
            )
        everything = np.hstack([_coded(p, g, c) for refs in clusters.values() for p, g in refs])
        s = np.linalg.svd(everything, compute_uv=False)
        np.testing.assert_allclose(result.merged[name].S, s, rtol=1e-6, atol=1e-9 * s[0])
        assert result.merged[name].count == 64
    groups = basis.write_bases(tmp_path / "bases.h5", result)
    assert "btf_basis/global/logY" in groups and "btf_basis/rough/U_Y" in groups
    ds = store.open_dataset(tmp_path / "bases.h5", "btf_basis/smooth/logY")
    assert ds.attrs["cluster"] == "smooth" and ds.sizes["material"] == 2
    B = ds.basis.values.astype(np.float64)
    assert np.linalg.norm(B.T @ B - np.eye(B.shape[1])) < 1e-5


def test_truncated_pipeline_is_near_optimal(database):
    clusters = {"all": list(database.values())}
    result = basis.fit_database(
        clusters,
        ranks=(8, 4, 4),
        cluster_rank=8,
        global_rank=6,
        channel_names=("logY", "U/Y", "V/Y"),
    )
    everything = np.hstack([_coded(p, g, 0) for p, g in database.values()])
    U = result.merged["logY"].U
    err = np.linalg.norm(everything - U @ (U.T @ everything)) / np.linalg.norm(everything)
    s = np.linalg.svd(everything, compute_uv=False)
    optimum = np.sqrt(np.sum(s[6:] ** 2) / np.sum(s**2))
    # truncating per material before merging loses a little against the SVD of everything;
    # the model's own energy bookkeeping bounds what the projection loses
    model = result.merged["logY"]
    bound = np.sqrt((model.energy - np.sum(model.S**2)) / model.energy)
    assert optimum <= err <= bound * (1 + 1e-9) and err <= 1.15 * optimum

"""The global model (cluster bases merged over all clusters) equals the SVD of every material."""

import numpy as np
import pytest
from cgstore.btfstore import sampling
from cgstore.btfstore.sparse.global_model import global_model
from cgstore.btfstore.sparse.linear_models import fit_cluster, read_model, write_model
from cgstore.btfstore.synthesis.database import generate_database
from cgstore.formats import store
from cgstore.formats.color_models import get_color_model
from cgstore.formats.errors import ParameterError

DIRS = sampling.dome1().subset([0, 10, 40, 90])  # 16 direction pairs


@pytest.fixture(scope="module")
def clusters(tmp_path_factory):
    path = tmp_path_factory.mktemp("global") / "db.h5"
    db = generate_database(path, ["wood", "metal"], 2, DIRS, DIRS, size=3, seed=2)
    by_class = {c: [e for e in db.entries if e.label == c] for c in db.classes()}
    # full material ranks (9 texels each): the merges lose nothing
    models = [
        fit_cluster(entries, rank=64, material_ranks=[9], cluster=c)
        for c, entries in by_class.items()
    ]
    return db, models


def _coded_columns(entry, channel):
    rgb = store.open_dataset(*entry.ref).reflectance.values.astype(np.float64)
    coded = get_color_model("yuv_log").encode(rgb, axis=2)[:, :, channel]
    return coded.reshape(coded.shape[0] * coded.shape[1], -1)


def test_global_model_equals_svd_of_all_training_materials(clusters, tmp_path):
    db, models = clusters
    glob = global_model(models, rank=20)
    assert glob.cluster == "global" and sorted(glob.training) == sorted(e.name for e in db.entries)
    for c in range(3):
        stacked = np.hstack([_coded_columns(e, c) for e in db.entries])  # 16 x 36
        s = np.linalg.svd(stacked, compute_uv=False)
        np.testing.assert_allclose(glob.bases[c].S, s[:16], rtol=1e-6, atol=1e-9 * s[0])
        U = glob.bases[c].U
        np.testing.assert_allclose(U.T @ U, np.eye(U.shape[1]), atol=1e-8)
    groups = write_model(tmp_path / "g.h5", glob)
    assert groups == ["/btf_basis/global/logY", "/btf_basis/global/U_Y", "/btf_basis/global/V_Y"]
    back = read_model(tmp_path / "g.h5", "btf_basis/global")
    np.testing.assert_allclose(back.bases[0].S, glob.bases[0].S, rtol=1e-6)


def test_global_model_refuses_bad_arguments(clusters):
    _, models = clusters
    with pytest.raises(ParameterError, match="no cluster models"):
        global_model([])
    with pytest.raises(ParameterError, match="rank must be >= 1, got 0"):
        global_model(models, rank=0)
    other = models[1].truncated(4)
    other.patch_size = 3
    with pytest.raises(ParameterError, match="patch size 3"):
        global_model([models[0], other])

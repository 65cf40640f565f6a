"""Block functions on a real LocalCluster of two worker processes equal the in-process run."""

import numpy as np
import pytest
from btfstore_fixtures import decaying_matrix, store_matrix
from cgstore.btfstore.factorize import distributed
from cgstore.btfstore.factorize.accuracy import abrdf_rmse, projection_error
from cgstore.btfstore.factorize.compress import compress_btf
from cgstore.btfstore.factorize.empca import empca
from cgstore.btfstore.factorize.merge import merged_svd
from cgstore.formats import store
from cgstore.formats.errors import NumericalError, StoreError


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as c,
    ):
        yield c


def _close(a, b, what):
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= 1e-6 * scale, what


def test_cluster_equals_in_process(tmp_path, client, monkeypatch):
    monkeypatch.setattr(distributed, "SCATTER_BYTES", 0)  # exercise the scatter path too
    B = decaying_matrix(60, 48, decay=0.8, seed=11)
    matrix, _ = store_matrix(tmp_path / "d.h5", B, (4, 5, 3, 8, 6), rows_per_block=1)
    # signs of singular vectors are fixed by the same seed and the same summation tree
    for fit in (
        lambda s: empca(matrix, 6, tol=1e-8, max_iter=100, compute_v=True, scheduler=s),
        lambda s: merged_svd(matrix, 6, compute_v=True, center=True, scheduler=s),
    ):
        here, there = fit(None), fit(client)
        _close(there.S, here.S, "S")
        _close(there.U @ np.diag(there.S) @ there.V, here.U @ np.diag(here.S) @ here.V, "USV")
        assert there.passes == here.passes
    res = empca(matrix, 6, compute_v=True)
    assert projection_error(matrix, res.U, scheduler=client) == pytest.approx(
        projection_error(matrix, res.U), rel=1e-9
    )
    np.testing.assert_allclose(
        abrdf_rmse(matrix, res.U, res.S, res.V, scheduler=client),
        abrdf_rmse(matrix, res.U, res.S, res.V),
        rtol=1e-9,
    )


def test_compress_on_cluster_and_errors_travel_back(tmp_path, client):
    B = np.abs(decaying_matrix(60, 48, seed=12)) + 0.01
    _, _ = store_matrix(tmp_path / "c.h5", B, (4, 5, 3, 8, 6))
    kwargs = dict(ranks="5,3,3", method="empca", tol=1e-9, max_iter=100)
    compress_btf(tmp_path / "c.h5", None, tmp_path / "here.h5", **kwargs)
    compress_btf(tmp_path / "c.h5", None, tmp_path / "there.h5", scheduler=client, **kwargs)
    a = store.open_dataset(tmp_path / "here.h5", decode=False).load()
    b = store.open_dataset(tmp_path / "there.h5", decode=False).load()
    for name in ("S", "U", "V"):
        _close(b[name].values.astype(float), a[name].values.astype(float), name)
    B[3, 40] = np.nan
    store_matrix(tmp_path / "bad.h5", B, (4, 5, 3, 8, 6), rows_per_block=2)
    with pytest.raises(NumericalError, match=r"bad\.h5:/btf/m.*column block y 6:8"):
        from cgstore.btfstore.factorize.matrix import BTFMatrix

        empca(BTFMatrix(tmp_path / "bad.h5", "btf/m", rows_per_block=2), 3, scheduler=client)


def test_connect_to_an_address(client):
    with distributed.connect(client.scheduler.address) as runner:
        assert isinstance(runner, distributed.DaskRunner)
        assert runner.map_reduce(_count_block, None, [(0, 2), (2, 5)]) == 5
    with pytest.raises(StoreError, match="no Dask scheduler answers at 'tcp://127.0.0.1:9'"):
        with distributed.connect("tcp://127.0.0.1:9", timeout_s=1):
            pass


def _count_block(matrix, y0, y1):
    return y1 - y0


def test_cli_compress_with_scheduler_address(tmp_path, client):
    from cgstore.tools.cli import main

    B = np.abs(decaying_matrix(60, 48, seed=13)) + 0.01
    store_matrix(tmp_path / "s.h5", B, (4, 5, 3, 8, 6))
    args = ["btf", "compress", str(tmp_path / "s.h5"), "--ranks", "4", "--tol", "1e-9"]
    assert main(args[:3] + [str(tmp_path / "here.h5")] + args[3:]) == 0
    there = [str(tmp_path / "there.h5"), "--scheduler", client.scheduler.address]
    assert main(args[:3] + there + args[3:]) == 0
    a = store.open_dataset(tmp_path / "here.h5", decode=False).load()
    b = store.open_dataset(tmp_path / "there.h5", decode=False).load()
    _close(b["S"].values, a["S"].values, "S")

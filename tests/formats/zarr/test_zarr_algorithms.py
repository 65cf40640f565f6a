"""Out-of-core algorithms read Zarr stores (local and on the S3 server) like HDF5 ones.

EM-PCA and merging (``compress_btf``), decoding, SPH statistics and index
search open a store through :mod:`cgstore.formats.storage`; on a real
``LocalCluster`` of two worker processes the workers reopen a Zarr store on
the S3 server by URL (a :class:`StoreURL` carrying its options), never a handle.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from cgstore.formats import convert, samples, store


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """The same small BTF, particles and descriptors as HDF5 and as Zarr."""
    d = tmp_path_factory.mktemp("algorithms")
    h5, zs = d / "s.h5", d / "s.zarr"
    store.write_datasets(
        h5,
        {
            "btf/sample": samples.sample_btf(n_dirs=6, size=16),
            "particles/falling_cube": samples.sample_particles(n_side=5),
            "descriptors/sample": samples.sample_descriptors(n_images=30),
        },
        chunks={"y": 4},
    )
    convert.convert(h5, zs)
    return h5, zs


def _factors(path):
    return store.open_dataset(path, "btf_factors/sample", decode=False).load()


def _close(a, b, what, rtol=1e-6):
    scale = max(float(np.abs(b).max()), 1e-300)
    assert float(np.abs(a - b).max()) <= rtol * scale, what


@pytest.mark.parametrize("method", ["empca", "merge"])
def test_compress_and_decode_from_zarr_equal_hdf5(stores, tmp_path, method):
    from cgstore.btfstore.factorize.compress import compress_btf
    from cgstore.formats.btf_decode import decode_factors

    h5, zs = stores
    kwargs = dict(ranks=4, method=method, layout="fmf", color_model=None)
    if method == "empca":
        kwargs.update(tol=1e-10, max_iter=200, seed=3)
    a, b = tmp_path / "a.h5", tmp_path / "b.zarr"  # the Zarr run also writes Zarr
    compress_btf(h5, "btf/sample", a, "btf_factors/sample", **kwargs)
    compress_btf(zs, "btf/sample", b, "btf_factors/sample", **kwargs)
    fa, fb = _factors(a), _factors(b)
    _close(fb.S.values, fa.S.values, "S")
    for fit in (fa, fb):
        assert fit.S.values.shape == (1, 4)
    usv = [np.einsum("grk,gk,gkyx->gryx", f.U.values, f.S.values, f.V.values) for f in (fa, fb)]
    _close(usv[1], usv[0], "U S V", rtol=1e-5)
    kw = dict(lights=[0, 3], region=(2, 1, 9, 7))
    np.testing.assert_allclose(
        decode_factors(b, "btf_factors/sample", **kw),
        decode_factors(a, "btf_factors/sample", **kw),
        rtol=1e-5,
        atol=1e-7,
    )


def test_sph_statistics_and_index_search_from_zarr_equal_hdf5(stores):
    from cgstore.retrieval.search import search_store
    from cgstore.sims.sph.analytics import run_stats

    h5, zs = stores
    group = "particles/falling_cube"
    xr.testing.assert_equal(run_stats(zs, group), run_stats(h5, group))  # attrs: the store
    rng = np.random.default_rng(5)
    queries = rng.random((3, 23 * 23, 31)).astype(np.float32)
    a = search_store(h5, "descriptors/sample", "nhog", queries, metric="sqeuclidean", k=5)
    b = search_store(
        zs, "descriptors/sample", "nhog", queries, metric="sqeuclidean", k=5, max_bytes=2**16
    )
    np.testing.assert_array_equal(b.indices, a.indices)
    np.testing.assert_allclose(b.scores, a.scores, rtol=1e-6)


def test_sparse_fit_inputs_from_zarr_equal_hdf5(stores, tmp_path):
    """The sparse fit's measured images and its stored models read from Zarr as from HDF5."""
    from cgstore.btfstore.sparse.linear_models import model_groups
    from cgstore.btfstore.sparse.measurements import StoredMeasurement

    h5, zs = stores
    plan = dict(light=(0, 2, 2, 5), view=(1, 0, 4, 3), color_model=None, shape=(16, 16))
    a = StoredMeasurement(str(h5), "/btf/sample", **plan).read(4, 12)
    b = StoredMeasurement(str(zs), "/btf/sample", **plan).read(4, 12)
    np.testing.assert_array_equal(b, a)
    f = samples.sample_btf_factors(samples.sample_btf(n_dirs=4, size=8), rank=3)
    basis = {"btf_basis/demo/Y": samples.sample_btf_basis(f)}
    store.write_datasets(tmp_path / "m.h5", basis)
    store.write_datasets(tmp_path / "m.zarr", basis)
    assert (
        model_groups(tmp_path / "m.zarr")
        == model_groups(tmp_path / "m.h5")
        == {"/btf_basis/demo": ["/btf_basis/demo/Y"]}
    )


def test_empca_on_a_local_cluster_reading_zarr_on_s3_by_url(stores, s3, tmp_path):
    """Two worker processes read the store on the S3 server themselves (URL + options)."""
    from cgstore.btfstore.factorize.compress import compress_btf
    from distributed import Client, LocalCluster

    h5, _ = stores
    url = s3.url("btf.zarr")
    convert.convert(h5, url, groups=["btf"])
    kwargs = dict(ranks=4, method="empca", layout="fmf", color_model=None, tol=1e-10)
    kwargs.update(max_iter=200, seed=3, rows_per_block=4)
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        compress_btf(url, "btf/sample", tmp_path / "there.h5", **kwargs, scheduler=client)
        # both worker processes read blocks from the S3 server themselves
        used_s3 = client.run(_reads_s3)
        assert len(used_s3) == 2 and all(used_s3.values()), used_s3
    compress_btf(h5, "btf/sample", tmp_path / "here.h5", **kwargs)
    here, there = _factors(tmp_path / "here.h5"), _factors(tmp_path / "there.h5")
    _close(there.S.values, here.S.values, "S")
    usv = [
        np.einsum("grk,gk,gkyx->gryx", f.U.values, f.S.values, f.V.values) for f in (here, there)
    ]
    _close(usv[1], usv[0], "U S V", rtol=1e-5)


def _reads_s3() -> bool:
    """In a worker: whether it has an s3fs filesystem open (it read the store by URL)."""
    import sys

    s3fs = sys.modules.get("s3fs")
    return s3fs is not None and bool(s3fs.S3FileSystem._cache)

"""Exact top-k search == brute-force numpy: in memory, packed, streamed, float16, on Dask."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.retrieval.search import (
    PackedIndex,
    merge_topk,
    search,
    search_sharded,
    search_store,
    select_topk,
)
from hypothesis import given, settings
from hypothesis import strategies as st


def brute(q, db, w, metric):
    """Independent reference: float64 numpy over the whole database."""
    q64, x = q.astype(np.float64), db.astype(np.float32).astype(np.float64)
    if metric == "intersection":
        s = -np.minimum(q64[:, None, :], x[None]).sum(-1)
    elif metric == "canberra":
        num = np.abs(q64[:, None] - x[None])
        den = np.abs(q64[:, None]) + np.abs(x[None])
        s = (np.divide(num, den, out=np.zeros_like(num), where=den > 0).sum(-1) * w[:, None]).sum(
            -1
        )
    else:
        s = (((q64[:, None] - x[None]) ** 2).sum(-1) * w[:, None]).sum(-1)
    order = np.argsort(s, axis=1, kind="stable")
    return np.take_along_axis(s, order, 1), order


def data(seed, n=400, cells=12, feats=31, nq=5, dtype=np.float32):
    rng = np.random.default_rng(seed)
    db = rng.normal(size=(n, cells, feats)).astype(dtype)
    db[rng.random(db.shape) < 0.1] = 0  # zeros: 0/0 terms in Canberra
    q = rng.normal(size=(nq, cells, feats)).astype(np.float32)
    q[rng.random(q.shape) < 0.1] = 0
    w = rng.random((nq, cells))
    w[w < 0.3] = 0
    return q, db, w


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("metric", ["canberra", "sqeuclidean"])
@pytest.mark.parametrize("method", ["numba", "blas"])
def test_weighted_search_equals_brute_force(seed, metric, method):
    # "blas" only changes the sqeuclidean path; canberra runs its numba kernel either way
    q, db, w = data(seed)
    res = search(q, db, metric=metric, k=7, weights=w, block_images=96, method=method)
    ref_s, ref_i = brute(q, db, w, metric)
    np.testing.assert_array_equal(res.indices, ref_i[:, :7])
    np.testing.assert_allclose(res.scores, ref_s[:, :7], rtol=2e-5, atol=1e-4)


def test_intersection_search_is_descending_and_exact():
    rng = np.random.default_rng(4)
    db = rng.random((300, 50)).astype(np.float32)
    q = rng.random((3, 50)).astype(np.float32)
    res = search(q, db, metric="intersection", k=5, block_images=64)
    ref_s, ref_i = brute(q, db, None, "intersection")
    np.testing.assert_array_equal(res.indices, ref_i[:, :5])
    np.testing.assert_allclose(res.scores, -ref_s[:, :5], rtol=1e-5)
    assert (np.diff(res.scores, axis=1) <= 0).all()


@pytest.mark.parametrize(
    ("metric", "method"), [("canberra", "numba"), ("sqeuclidean", "numba"), ("sqeuclidean", "blas")]
)
def test_float16_database_and_exclusion(metric, method):
    q, db, w = data(5, dtype=np.float16)
    db[0, 0, :3] = np.array([6e-8, -3e-5, 65000], dtype=np.float16)  # subnormals, large
    q = db[[3, 10]].astype(np.float32)
    res = search(q, db, metric=metric, k=4, weights=w[:2], exclude=[3, 10], method=method)
    ref_s, ref_i = brute(q, db, w[:2], metric)
    assert 3 not in res.indices[0] and 10 not in res.indices[1]
    np.testing.assert_array_equal(res.indices, ref_i[:, 1:5])  # rank 0 is the query itself


def test_every_float16_decodes_exactly():
    from cgstore.retrieval.kernels import half_to_float32

    bits = np.arange(65536, dtype=np.uint16)  # zeros, subnormals, normals, inf, nan
    ref = bits.view(np.float16).astype(np.float32)
    got = half_to_float32(bits.reshape(4, -1)).ravel()
    np.testing.assert_array_equal(got, ref)  # NaN == NaN position-wise here
    assert np.array_equal(np.signbit(got), np.signbit(ref))


def test_float16_intersection():
    rng = np.random.default_rng(9)
    db = rng.random((200, 40)).astype(np.float16)
    q = rng.random((2, 40)).astype(np.float32)
    res = search(q, db, metric="intersection", k=5, block_images=64)
    ref_s, ref_i = brute(q, db, None, "intersection")
    np.testing.assert_array_equal(res.indices, ref_i[:, :5])


def test_unweighted_and_k_larger_than_database():
    q, db, _ = data(6, n=5)
    res = search(q[0], db, metric="canberra", k=8)
    ref_s, ref_i = brute(q[:1], db, np.ones((1, db.shape[1])), "canberra")
    np.testing.assert_array_equal(res.indices[0, :5], ref_i[0])
    assert (res.indices[0, 5:] == -1).all() and np.isinf(res.scores[0, 5:]).all()


def test_ties_are_broken_by_index_and_merge_is_consistent():
    s = np.array([[1.0, 0.5, 0.5, 2.0, 0.5]])
    idx = np.array([10, 4, 7, 1, 2])
    bs, bi = select_topk(s, idx, 3)
    assert bi.tolist() == [[2, 4, 7]]
    ms, mi = merge_topk([select_topk(s[:, :2], idx[:2], 3), select_topk(s[:, 2:], idx[2:], 3)], 3)
    assert mi.tolist() == bi.tolist() and ms.tolist() == bs.tolist()


@pytest.fixture(scope="module")
def store_with_nhog(tmp_path_factory):
    from cgstore.formats import store
    from cgstore.formats.schemas import descriptors

    q, db, w = data(7, n=700, cells=9, nq=3)
    ds = descriptors.from_numpy(
        ["c"] * len(db),
        ["d"] * len(db),
        [f"{i}.png" for i in range(len(db))],
        ["0" * 64] * len(db),
        parameters={"test": True},
        nhog=db,
    )
    path = tmp_path_factory.mktemp("search") / "index.h5"
    with store.create(path) as st:
        st.write_dataset("descriptors", ds, chunks={"image": 64})
    return path, q, db, w


def test_store_streaming_equals_brute_force(store_with_nhog):
    path, q, db, w = store_with_nhog
    res = search_store(
        path,
        "descriptors",
        "nhog",
        q,
        metric="canberra",
        k=6,
        weights=w,
        max_bytes=64 * 9 * 31 * 4 * 2,
    )
    ref_s, ref_i = brute(q, db, w, "canberra")
    np.testing.assert_array_equal(res.indices, ref_i[:, :6])
    part = search_store(
        path, "descriptors", "nhog", q, metric="canberra", k=6, weights=w, start=100, stop=300
    )
    assert ((part.indices >= 100) & (part.indices < 300)).all()


def test_sharded_search_on_a_local_cluster(store_with_nhog, local_cluster):
    from distributed import Client

    path, q, db, w = store_with_nhog
    ref_s, ref_i = brute(q, db, w, "sqeuclidean")
    with Client(local_cluster) as client:
        res = search_sharded(
            path,
            "descriptors",
            "nhog",
            q,
            metric="sqeuclidean",
            k=6,
            weights=w,
            n_shards=5,
            client=client,
        )
        assert len(client.scheduler_info()["workers"]) == 2
    np.testing.assert_array_equal(res.indices, ref_i[:, :6])
    local = search_sharded(
        path, "descriptors", "nhog", q, metric="sqeuclidean", k=6, weights=w, n_shards=3
    )
    np.testing.assert_array_equal(local.indices, ref_i[:, :6])


def test_bad_metric_and_weights():
    q, db, w = data(8, n=10)
    with pytest.raises(ValueError, match="unknown metric 'cosine'"):
        search(q, db, metric="cosine")
    with pytest.raises(ValueError, match="expected 12 cells per query, got 5"):
        search(q, db, metric="canberra", weights=np.ones((5, 5)))


@settings(max_examples=60, deadline=None)
@given(
    scores=st.lists(st.integers(0, 6), min_size=1, max_size=40),
    cuts=st.lists(st.integers(0, 40), max_size=4),
    k=st.integers(1, 12),
)
def test_merging_partial_topk_lists_equals_the_global_topk(scores, cuts, k):
    """Any split of the images into shards, merged, gives the global top-k (ties by index)."""
    s = np.array([scores], dtype=np.float64)  # few distinct values: many ties
    idx = np.arange(s.shape[1])
    edges = sorted({0, s.shape[1], *[min(c, s.shape[1]) for c in cuts]})
    parts = [
        select_topk(s[:, a:b], idx[a:b], k) for a, b in zip(edges[:-1], edges[1:], strict=True)
    ]
    ms, mi = merge_topk(parts, k)
    order = np.lexsort((idx, s[0]))[:k]
    np.testing.assert_array_equal(mi[0, : order.size], order)
    np.testing.assert_array_equal(ms[0, : order.size], s[0, order])
    assert (mi[0, order.size :] == -1).all()


def test_intersection_ties_are_broken_by_index():
    rng = np.random.default_rng(11)
    rows = (rng.integers(0, 5, (4, 300)) / 576.0).astype(np.float32)  # SP-SIFT-like bins
    db = np.tile(rows, (25, 1))  # every row 25 times: exact ties
    res = search(db[2], db, metric="intersection", k=30, block_images=16)
    ref_s, ref_i = brute(db[2][None], db, None, "intersection")
    np.testing.assert_array_equal(res.indices[0], ref_i[0, :30])
    assert res.indices[0, :25].tolist() == list(range(2, 100, 4))


def sparse_weights(kind, nq, cells, rng):
    """Weights with the sparsity patterns of VA: random zeros, none, one cell, runs, all."""
    if kind == "random":
        w = rng.random((nq, cells))
        w[w < 0.5] = 0
    elif kind == "all-zero":
        w = np.zeros((nq, cells))
    elif kind == "one-cell":
        w = np.zeros((nq, cells))
        w[np.arange(nq), rng.integers(0, cells, nq)] = rng.random(nq) + 0.1
    elif kind == "runs":  # long runs of consecutive active cells, split by the run cap
        w = np.zeros((nq, cells))
        w[:, 1:11] = rng.random((nq, 10)) + 0.1
        w[:, 13] = 2.0
    else:
        w = np.ones((nq, cells))
    return w


@pytest.mark.parametrize("kind", ["random", "all-zero", "one-cell", "runs", "ones"])
@pytest.mark.parametrize("metric", ["canberra", "sqeuclidean"])
@pytest.mark.parametrize("dtype", [np.float32, np.float16])
def test_sparse_weights_packed_and_streamed_equal_brute_force(kind, metric, dtype):
    q, db, _ = data(12, n=600, cells=16, feats=31, nq=4, dtype=dtype)  # 600: a partial block
    w = sparse_weights(kind, 4, 16, np.random.default_rng(3))
    ref_s, ref_i = brute(q, db, w, metric)
    packed = PackedIndex.from_array(db)
    assert packed.packed.dtype == dtype and packed.packed.shape == (3, 16, 31, 256)
    for res in (
        packed.search(q, metric=metric, k=9, weights=w),
        search(q, db, metric=metric, k=9, weights=w, block_images=128, method="numba"),
    ):
        np.testing.assert_array_equal(res.indices, ref_i[:, :9])
        np.testing.assert_allclose(res.scores, ref_s[:, :9], rtol=2e-5, atol=1e-4)
    if kind == "all-zero":  # every image scores 0: ties, broken by index
        assert (res.scores == 0).all() and res.indices[0].tolist() == list(range(9))


def test_packed_index_intersection_exclusion_and_small_database():
    rng = np.random.default_rng(13)
    rows = (rng.integers(0, 5, (4, 300)) / 576.0).astype(np.float32)
    db = np.tile(rows, (25, 1))  # exact ties: broken by index
    res = PackedIndex.from_array(db).search(db[2], metric="intersection", k=30)
    ref_s, ref_i = brute(db[2][None], db, None, "intersection")
    np.testing.assert_array_equal(res.indices[0], ref_i[0, :30])
    q, small, w = data(14, n=5)
    res = PackedIndex.from_array(small).search(
        q[:2], metric="canberra", k=8, weights=w[:2], exclude=[1, 4]
    )
    ref_s, ref_i = brute(q[:2], small, w[:2], "canberra")
    assert 1 not in res.indices[0] and 4 not in res.indices[1]
    assert (res.indices[:, 4:] == -1).all() and np.isinf(res.scores[:, 4:]).all()
    np.testing.assert_array_equal(res.indices[0, :4], [i for i in ref_i[0] if i != 1])


def test_packed_index_from_store_equals_from_array_and_respects_the_budget(store_with_nhog):
    from cgstore.formats.errors import StoreError

    path, q, db, w = store_with_nhog
    # 64-image chunks in blocks of 256: blocks are filled from several chunks
    index = PackedIndex.from_store(path, "descriptors", "nhog", max_bytes=64 * 9 * 31 * 4 * 3)
    np.testing.assert_array_equal(index.packed, PackedIndex.from_array(db).packed)
    res = index.search(q, metric="canberra", k=6, weights=w)
    ref_s, ref_i = brute(q, db, w, "canberra")
    np.testing.assert_array_equal(res.indices, ref_i[:, :6])
    half = PackedIndex.from_store(path, "descriptors", "nhog", dtype="float16")
    assert half.nbytes * 2 == index.nbytes == PackedIndex.packed_nbytes(db.shape, "float32")
    with pytest.raises(StoreError, match=r"needs 0\.00 GiB, more than the memory budget"):
        PackedIndex.from_store(path, "descriptors", "nhog", memory_budget=1000)


def test_active_runs_split_at_zero_cells_and_at_the_cap():
    from cgstore.retrieval.kernels import active_runs

    w = np.array([[0, 1, 1, 1, 0, 2, 0, 0, 3, 3], [0] * 10])
    wf, starts, stops, n_runs = active_runs(w, 4, max_run=8)
    assert n_runs.tolist() == [4, 0]
    assert list(zip(starts[0], stops[0], strict=True)) == [(4, 12), (12, 16), (20, 24), (32, 40)]
    assert wf.shape == (2, 40) and wf[0, 20:24].tolist() == [2.0] * 4


@pytest.mark.parametrize("threads", [2, 3])
@pytest.mark.parametrize("metric", ["canberra", "sqeuclidean", "intersection"])
def test_packed_search_split_over_threads_equals_brute_force(threads, metric):
    # 1100 images: 5 blocks (the last one partial) split into chunks over 2 or 3 threads
    q, db, w = data(21, n=1100, cells=6, feats=31, nq=3)
    if metric == "intersection":
        q, db, w = np.abs(q.reshape(3, -1)), np.abs(db.reshape(1100, -1)), None
    res = PackedIndex.from_array(db).search(q, metric=metric, k=12, weights=w, threads=threads)
    ref_s, ref_i = brute(q, db, w, metric)
    ref_s = -ref_s if metric == "intersection" else ref_s
    np.testing.assert_array_equal(res.indices, ref_i[:, :12])
    np.testing.assert_allclose(res.scores, ref_s[:, :12], rtol=2e-5, atol=1e-4)


def test_block_pool_covers_every_block_once_and_reraises():
    from cgstore.retrieval.blockpool import run_blocks

    for n_blocks, threads in [(1, 2), (5, 2), (7, 3), (40, 2), (3, 8)]:
        hits = np.zeros(n_blocks, dtype=int)

        def count(a, b, hits=hits):
            hits[a:b] += 1

        run_blocks(count, n_blocks, threads)
        assert hits.tolist() == [1] * n_blocks

    def fail(a, b):
        if a > 0:
            raise ValueError(f"block {a}")

    with pytest.raises(ValueError, match="block"):
        run_blocks(fail, 8, 2)


def test_packed_searches_from_concurrent_threads_equal_brute_force():
    from concurrent.futures import ThreadPoolExecutor

    q, db, w = data(22, n=1300, cells=6, feats=31, nq=2)
    index = PackedIndex.from_array(db)
    ref_s, ref_i = brute(q, db, w, "canberra")
    with ThreadPoolExecutor(3) as callers:  # callers asking for different thread counts
        results = list(
            callers.map(
                lambda t: index.search(q, metric="canberra", k=5, weights=w, threads=t),
                [2, 3, 4, 2, 3, 4],
            )
        )
    for res in results:
        np.testing.assert_array_equal(res.indices, ref_i[:, :5])


@pytest.mark.parametrize("metric", ["canberra", "sqeuclidean", "intersection"])
def test_streamed_blocks_split_over_threads_equal_brute_force(metric, monkeypatch):
    import cgstore.retrieval.search as search_module

    monkeypatch.setattr(search_module, "SERIAL_BELOW", 0)  # every block on the thread pool
    monkeypatch.setattr(search_module, "default_threads", lambda: 3)
    q, db, w = data(23, n=500, cells=6, feats=31, nq=3)
    if metric == "intersection":
        q, db, w = np.abs(q.reshape(3, -1)), np.abs(db.reshape(500, -1)), None
    res = search(q, db, metric=metric, k=8, weights=w, block_images=200, method="numba")
    ref_s, ref_i = brute(q, db, w, metric)
    np.testing.assert_array_equal(res.indices, ref_i[:, :8])


def test_block_pool_works_in_a_forked_child():
    import multiprocessing

    from cgstore.retrieval.blockpool import run_blocks

    run_blocks(lambda a, b: None, 4, 2)  # the parent's pool exists before the fork
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        # a child using the parent's (threadless) pool would wait forever: fail instead
        assert pool.apply_async(_pool_in_child).get(timeout=60) == list(range(6))


def _pool_in_child() -> list[int]:
    from cgstore.retrieval.blockpool import run_blocks

    out = np.zeros(6, dtype=int)

    def fill(a, b):
        out[a:b] = np.arange(a, b)

    run_blocks(fill, 6, 2)  # would hang on the parent's dead pool threads without the reset
    return out.tolist()

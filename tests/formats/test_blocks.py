"""Block iteration: reductions over blocks equal in-memory results for any shape and chunking."""

from __future__ import annotations

import h5netcdf
import numpy as np
import pytest
from cgstore.formats.blocks import block_length, iter_blocks, variable_info
from cgstore.formats.errors import SchemaError, StoreError
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st


@st.composite
def stored_arrays(draw):
    ndim = draw(st.integers(1, 4))
    shape = tuple(draw(st.lists(st.integers(1, 9), min_size=ndim, max_size=ndim)))
    chunks = tuple(draw(st.integers(1, s)) for s in shape)
    axis = draw(st.integers(0, ndim - 1))
    length = draw(st.one_of(st.none(), st.integers(1, 12)))
    max_bytes = draw(st.integers(1, 4096))
    seed = draw(st.integers(0, 2**31 - 1))
    return shape, chunks, axis, length, max_bytes, seed


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(case=stored_arrays())
def test_block_reductions_equal_in_memory(tmp_path, case):
    shape, chunks, axis, length, max_bytes, seed = case
    data = np.random.default_rng(seed).normal(size=shape).astype(np.float32)
    dims = tuple(f"d{i}" for i in range(len(shape)))
    path = tmp_path / f"b{seed}.h5"
    with h5netcdf.File(path, "w") as f:
        g = f.create_group("grp")
        g.dimensions = dict(zip(dims, shape, strict=True))
        v = g.create_variable("v", dims, dtype="f4", chunks=chunks)
        v[...] = data
    total = np.zeros(tuple(s for i, s in enumerate(shape) if i != axis), np.float64)
    seen = []
    for block in iter_blocks(path, "grp", "v", dims[axis], length=length, max_bytes=max_bytes):
        assert block.data.shape[axis] == block.stop - block.start
        total += block.data.astype(np.float64).sum(axis=axis)
        seen.append((block.start, block.stop))
    assert seen[0][0] == 0 and seen[-1][1] == shape[axis]
    assert all(a[1] == b[0] for a, b in zip(seen, seen[1:], strict=False))
    np.testing.assert_allclose(total, data.astype(np.float64).sum(axis=axis), rtol=1e-12, atol=1e-9)
    path.unlink()


def test_blocks_are_chunk_aligned_and_bounded(sample_store):
    info = variable_info(sample_store, "btf/sample", "reflectance")
    per_light = int(np.prod(info["shape"][1:])) * 4
    blocks = list(
        iter_blocks(sample_store, "btf/sample", "reflectance", "light", max_bytes=3 * per_light)
    )
    assert [b.stop - b.start for b in blocks] == [3, 3, 3, 3, 1]
    assert max(b.data.nbytes for b in blocks) <= 3 * per_light


def test_selection_reads_only_the_asked_part(sample_store, sample_datasets):
    ref = sample_datasets["btf/sample"].reflectance.values
    blocks = list(
        iter_blocks(
            sample_store,
            "btf/sample",
            "reflectance",
            "y",
            length=10,
            selection={"channel": 1, "view": slice(2, 4)},
        )
    )
    got = np.concatenate([b.data for b in blocks], axis=2)
    np.testing.assert_array_equal(got, ref[:, 2:4, 1])


def test_start_stop_window(sample_store, sample_datasets):
    ref = sample_datasets["particles/falling_cube"].position.values
    blocks = list(
        iter_blocks(
            sample_store, "particles/falling_cube", "position", "frame", start=1, stop=5, length=2
        )
    )
    assert [(b.start, b.stop) for b in blocks] == [(1, 3), (3, 5)]
    np.testing.assert_array_equal(np.concatenate([b.data for b in blocks]), ref[1:5])


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"variable": "nope", "dim": "y"}, StoreError, r"variable 'nope': no such variable"),
        (
            {"variable": "reflectance", "dim": "frame"},
            SchemaError,
            r"has dims \(light, view, channel, y, x\), not 'frame'",
        ),
        (
            {"variable": "reflectance", "dim": "y", "selection": {"q": 0}},
            SchemaError,
            r"cannot select 'q'",
        ),
    ],
)
def test_block_errors(sample_store, kwargs, error, message):
    with pytest.raises(error, match=message):
        list(iter_blocks(sample_store, "btf/sample", **kwargs))


def test_block_length_rules():
    assert block_length((10, 10), 0, 8, None, length=4) == 4
    assert block_length((10, 10), 0, 8, 3, max_bytes=1) == 3  # never below one chunk
    assert block_length((10, 10), 0, 8, None, max_bytes=1) == 1
    with pytest.raises(ValueError, match="block length must be >= 1"):
        block_length((10,), 0, 8, None, length=0)

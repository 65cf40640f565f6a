"""``store.write_dataset``: the one way to write a dataset, and what ``if_exists`` keeps.

The reference is h5py itself: every group other than the replaced one must read back
with the same arrays and the same attributes as before the write.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from cgstore.formats import store
from cgstore.formats.errors import ParameterError, StoreError


def _snapshot(path) -> dict[str, tuple[np.ndarray | None, dict]]:
    """Every HDF5 object of the file: (array or None for a group, attributes) by name."""
    out: dict[str, tuple[np.ndarray | None, dict]] = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            attrs = {
                k: np.asarray(v).tolist()
                for k, v in obj.attrs.items()
                if k not in ("DIMENSION_LIST", "REFERENCE_LIST")  # object references
            }
            data = obj[()] if isinstance(obj, h5py.Dataset) else None
            out[name] = (data, attrs)

        f.visititems(visit)
    return out


def _assert_same(a: dict, b: dict, prefix_skip: str) -> None:
    kept_a = {k: v for k, v in a.items() if not k.startswith(prefix_skip)}
    kept_b = {k: v for k, v in b.items() if not k.startswith(prefix_skip)}
    assert sorted(kept_a) == sorted(kept_b)
    for name, (data, attrs) in kept_a.items():
        other, other_attrs = kept_b[name]
        assert attrs == other_attrs, name
        if data is None:
            assert other is None, name
        else:
            np.testing.assert_array_equal(np.asarray(data), np.asarray(other), err_msg=name)


def test_replace_group_keeps_every_other_group_byte_for_byte(sample_store, sample_datasets):
    before = _snapshot(sample_store)
    assert any(k.startswith("gaze/") for k in before) and any(k.startswith("btf/") for k in before)
    smaller = sample_datasets["btf/sample"].isel(y=slice(0, 4))
    assert store.write_dataset(sample_store, "btf/sample", smaller, if_exists="replace_group") == (
        "/btf/sample"
    )
    after = _snapshot(sample_store)
    _assert_same(before, after, "btf/sample")
    assert after["btf/sample/reflectance"][0].shape[-2] == 4
    assert before["btf/sample/reflectance"][0].shape[-2] != 4


def test_fail_adds_a_new_group_and_refuses_an_existing_one_naming_force(
    sample_store, sample_datasets
):
    before_bytes = sample_store.read_bytes()
    with pytest.raises(StoreError, match=r"btf/sample: group already exists; pass --force"):
        store.write_dataset(sample_store, "btf/sample", sample_datasets["btf/sample"])
    assert sample_store.read_bytes() == before_bytes  # refused before the rename
    before = _snapshot(sample_store)
    store.write_dataset(sample_store, "btf/copy", sample_datasets["btf/sample"])
    after = _snapshot(sample_store)
    _assert_same(before, after, "btf/copy")
    np.testing.assert_array_equal(
        after["btf/copy/reflectance"][0], sample_datasets["btf/sample"]["reflectance"].values
    )


def test_replace_file_drops_the_other_groups(sample_store, sample_datasets):
    groups = {d.group for d in store.list_datasets(sample_store)}
    assert len(groups) > 1
    store.write_dataset(
        sample_store, "btf/only", sample_datasets["btf/sample"], if_exists="replace_file"
    )
    assert [d.group for d in store.list_datasets(sample_store)] == ["/btf/only"]


def test_new_file_and_unknown_if_exists(tmp_path, sample_datasets):
    path = tmp_path / "new.h5"
    written = store.write_datasets(path, iter([("btf/a", sample_datasets["btf/sample"])]))
    assert written == ["/btf/a"] and [d.group for d in store.list_datasets(path)] == written
    with pytest.raises(ParameterError, match=r"if_exists='overwrite'; expected one of fail"):
        store.write_dataset(path, "btf/a", sample_datasets["btf/sample"], if_exists="overwrite")


def test_a_file_that_is_no_store_is_replaced_only_with_force(tmp_path, sample_datasets):
    path = tmp_path / "notes.h5"
    path.write_bytes(b"precious")
    with pytest.raises(
        StoreError, match=r"notes.h5: already exists and is not an HDF5 store; pass"
    ):
        store.write_dataset(path, "btf/a", sample_datasets["btf/sample"])
    assert path.read_bytes() == b"precious"
    store.write_dataset(path, "btf/a", sample_datasets["btf/sample"], if_exists="replace_group")
    assert [d.group for d in store.list_datasets(path)] == ["/btf/a"]

"""Fixtures of the retrieval tests: a tiny PACS tree (symlinks, never copies) and small indexes."""

from __future__ import annotations

from pathlib import Path

import pytest
from retrieval_trees import PACS, make_tree


@pytest.fixture(scope="session")
def pacs_dir() -> Path:
    if not PACS.is_dir():
        raise RuntimeError(f"the shared PACS subset is missing: expected {PACS}")
    return PACS


@pytest.fixture(scope="session")
def tiny_params():
    from cgstore.retrieval.describe import Parameters

    return Parameters(
        descriptors=("spsift", "gist", "nhog", "fhog"),
        saliency="spectral",
        words=12,
        vocab_images=8,
        vocab_sample=4000,
        vocab_max_iter=10,
    )


@pytest.fixture(scope="session")
def tiny_index(tmp_path_factory, tiny_params) -> tuple[Path, Path]:
    """(tree, index) of 2 domains x 2 classes x 3 images, built in-process."""
    from cgstore.retrieval.index import build_index

    root = tmp_path_factory.mktemp("pacs_tree")
    tree = make_tree(root / "tree", n=3)
    out = root / "index.h5"
    report = build_index([tree], out, params=tiny_params, workers=1)
    assert report.indexed == 12 and not report.failed
    return tree, out


@pytest.fixture(scope="session")
def local_cluster():
    """A real ``distributed.LocalCluster`` with 2 worker processes, shared by the tests."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield cluster

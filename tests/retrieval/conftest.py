"""Fixtures of the retrieval tests: a tiny PACS tree (symlinks, never copies) and small indexes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# ``tests/`` is on sys.path (tests/conftest.py), where ``tests/tools`` would shadow the
# ``tools`` package as a namespace package; the repository root must come first.
ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path[:1]:
    sys.path.insert(0, str(ROOT))

PACS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "images" / "pacs_subset"


def pacs_files(domain: str, label: str, n: int) -> list[Path]:
    files = sorted((PACS / domain / label).iterdir())[:n]
    if len(files) < n:
        raise RuntimeError(f"PACS subset missing: expected {n} images in {PACS / domain / label}")
    return files


def make_tree(root: Path, domains=("photo", "sketch"), labels=("dog", "house"), n=2) -> Path:
    """``root/domain/label/file`` symlinks to real PACS images."""
    for d in domains:
        for lab in labels:
            (root / d / lab).mkdir(parents=True, exist_ok=True)
            for f in pacs_files(d, lab, n):
                (root / d / lab / f.name).symlink_to(f.resolve())
    return root


@pytest.fixture(scope="session")
def pacs_dir() -> Path:
    if not PACS.is_dir():
        raise RuntimeError(f"the shared PACS subset is missing: expected {PACS}")
    return PACS


@pytest.fixture(scope="session")
def tiny_params():
    from retrieval.describe import Parameters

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
    from retrieval.index import build_index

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

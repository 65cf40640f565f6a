"""Shared fixtures: the real sample data folder and small generated stores."""

from __future__ import annotations

from pathlib import Path

import pytest

#: ../shared/data beside the repository (read-only; never copied into the project).
DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA_DIR.is_dir():
        raise RuntimeError(f"the shared sample data is missing: expected {DATA_DIR}")
    return DATA_DIR


@pytest.fixture(scope="session")
def sample_datasets() -> dict:
    from cgstore.formats.samples import sample_store_datasets

    return sample_store_datasets(seed=0)


@pytest.fixture()
def sample_store(tmp_path: Path, sample_datasets: dict) -> Path:
    from cgstore.formats import store

    path = tmp_path / "sample.h5"
    store.write_datasets(path, sample_datasets)
    return path

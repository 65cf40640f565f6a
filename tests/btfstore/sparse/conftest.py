"""Fixtures of the sparse-reconstruction tests: a tiny generated database (Dome I subset, 8x8)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    """Tiny LAPACK calls thrash with several BLAS threads on a busy 2-core machine."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


@pytest.fixture(scope="session")
def tiny_sampling():
    """Ten Dome I directions (100 direction pairs)."""
    from cgstore.btfstore.sampling import dome1

    return dome1().subset([0, 3, 9, 14, 25, 40, 57, 80, 101, 130])


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory, tiny_sampling):
    """Two classes x 3 generated 8x8 materials in one store."""
    from cgstore.btfstore.synthesis.database import generate_database

    path = tmp_path_factory.mktemp("sparse") / "db.h5"
    return generate_database(path, ["leather", "wood"], 3, tiny_sampling, tiny_sampling, size=8)


@pytest.fixture(scope="session")
def tiny_models(tiny_db):
    """ABRDF (p=1) and ABTF (p=3) models of the leather cluster (2 training materials)."""
    from cgstore.btfstore.sparse.linear_models import fit_cluster

    train, _ = tiny_db.split(1)
    members = train.cluster("leather")
    return {
        1: fit_cluster(members, patch_size=1, rank=40, material_ranks=[30, 15, 15]),
        3: fit_cluster(members, patch_size=3, rank=8, material_ranks=[4]),
    }


@pytest.fixture(scope="session")
def tiny_dfmf(tmp_path_factory, tiny_db):
    """The leather materials of ``tiny_db`` as Bonn DFMF files (the project's own writer),
    converted back into ``btf_factors`` stores: ``[(store, group), ...]``, plus the decoded
    ``btf`` of each factor store (the reference a full decode gives)."""
    from cgstore.btfstore.factorize.compress import compress_btf
    from cgstore.formats.btf_decode import decoded_btf
    from cgstore.formats.convert import convert
    from cgstore.formats.store import write_dataset

    folder = tmp_path_factory.mktemp("dfmf")
    factors, decoded = [], []
    for i, e in enumerate(tiny_db.cluster("leather")):
        packed = folder / f"f{i}.h5"
        compress_btf(e.path, e.group, packed, "btf_factors/m", ranks=(12, 6, 6))
        convert(packed, folder / f"m{i}.btf", to_format="ubo2014")
        store = folder / f"m{i}.h5"
        convert(folder / f"m{i}.btf", store)
        factors.append((str(store), f"/btf/m{i}"))
        full = folder / f"d{i}.h5"
        write_dataset(full, "btf/d", decoded_btf(store, f"/btf/m{i}", dtype="float64"))
        decoded.append((str(full), "/btf/d"))
    return factors, decoded

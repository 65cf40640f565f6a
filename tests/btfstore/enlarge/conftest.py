"""A small stored wood BTF (8 Dome I directions, 16 x 32 texels) for the enlargement tests."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def wood_store(tmp_path_factory: pytest.TempPathFactory) -> str:
    from cgstore.btfstore import sampling
    from cgstore.btfstore.synthesis import generator
    from cgstore.btfstore.synthesis.materials import make_material

    dirs = sampling.dome1().subset(np.arange(0, 151, 19))  # 8 directions incl. the top one
    path = tmp_path_factory.mktemp("enlarge") / "wood.h5"
    material = make_material("wood", (16, 32), seed=3, rings=2)
    generator.write_generated(path, "btf/wood", material, dirs, dirs)
    return str(path)

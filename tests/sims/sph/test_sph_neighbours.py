"""Neighbour lists against brute force (open and periodic axes, both build paths)."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.sims.sph.grid import build_neighbours


def _brute(x, radius, box):
    d = x[:, None, :] - x[None, :, :]
    for k in range(3):
        if box[k] > 0:
            d[..., k] -= box[k] * np.floor(d[..., k] / box[k] + 0.5)
    r2 = (d**2).sum(-1)
    return [set(np.flatnonzero(row < radius * radius).tolist()) for row in r2]


@pytest.mark.parametrize("box", [(0.0, 0.0, 0.0), (1.0, 0.0, 0.6), (1.0, 0.8, 0.6)])
def test_lists_equal_brute_force_and_both_paths_agree(box):
    rng = np.random.default_rng(7)
    box = np.array(box)
    x = rng.uniform(0, 1, (700, 3)) * np.where(box > 0, box, 1.0)
    x[:50] = np.round(x[:50] * 8) / 8  # particles exactly on cell faces
    radius = 0.13
    ref = _brute(x, radius, box)
    counted = build_neighbours(x, radius, box)  # count + fill passes
    capped = build_neighbours(x, radius, box, capacity=200)  # one pass into a buffer
    for nb in (counted, capped):
        got = [set(nb.index[nb.start[i] : nb.start[i + 1]].tolist()) for i in range(len(x))]
        assert got == ref
    assert np.array_equal(counted.start, capped.start)
    assert np.array_equal(counted.index, capped.index)  # same order: same sums downstream
    short = build_neighbours(x, radius, box, capacity=3)  # capacity exceeded: falls back
    assert np.array_equal(short.index, counted.index)

"""The instance generator (appendix A) keeps each box's split weight instead of recomputing all of them at every
split: the same instances for the same seed as the direct algorithm, in linear Python work per split."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sb3_r2.envs.generator import generate


def direct(dim: int, n_items: int, side: int, seed: int) -> tuple[np.ndarray, ...]:
    """The algorithm as first written: every box's weight recomputed before each split."""
    rng = np.random.default_rng(seed)
    lo, sz = [np.zeros(dim, dtype=np.int64)], [np.full(dim, side, dtype=np.int64)]
    while len(sz) < n_items:
        vol = np.array([float(np.prod(s)) if s.max() >= 2 else 0.0 for s in sz])
        k = int(rng.choice(len(sz), p=vol / vol.sum()))
        box_lo, box = lo.pop(k), sz.pop(k)
        edge = np.where(box >= 2, box, 0).astype(np.float64)
        axis = int(rng.choice(dim, p=edge / edge.sum()))
        e = int(box[axis])
        cuts = np.arange(1, e)
        w = np.minimum(cuts, e - cuts).astype(np.float64)
        cut = int(rng.choice(cuts, p=w / w.sum()))
        a, b = box.copy(), box.copy()
        a[axis], b[axis] = cut, e - cut
        b_lo = box_lo.copy()
        b_lo[axis] += cut
        lo += [box_lo, b_lo]
        sz += [a, b]
    order = rng.permutation(n_items)
    sizes = np.stack(sz)[order]
    return np.stack([s[rng.permutation(dim)] for s in sizes]), np.stack(lo)[order], sizes


@pytest.mark.parametrize(
    "dim, n_items, side", [(2, 1, 10), (2, 10, 10), (3, 10, 10), (2, 100, 10), (3, 200, 30), (2, 400, 200)]
)
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_the_same_instances_as_the_direct_algorithm(dim, n_items, side, seed):
    got = generate(dim, n_items, side, seed, return_solution=True)
    assert all(np.array_equal(x, y) for x, y in zip(got, direct(dim, n_items, side, seed)))


def test_thousands_of_items_take_seconds_not_minutes():
    t = time.process_time()
    items = generate(2, 4000, 200, 0)
    spent = time.process_time() - t
    assert len(items) == 4000 and int(np.prod(items, axis=1).sum()) == 200 * 200
    assert spent < 10, spent  # the direct algorithm took 39 CPU s here

"""The extreme-point moves found through a grid over the floor (:mod:`sb3_r2.baselines.ep_grid`, used from
:data:`GRID_MIN_PLACED` placed items) are those of the plain scan over every placed item (:func:`_moves_kernel`), in
the same order, so ``ep`` packs every instance as it did before the grid."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines import extreme_points as xp
from sb3_r2.baselines.ep_grid import grid_moves_kernel
from sb3_r2.envs.generator import check_generator, generate_set
from sb3_r2.envs.geometry import orientations


def _same(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
    return all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, b))


@st.composite
def boxes_and_points(draw):
    """Arbitrary boxes (overlapping or not: the equivalence needs only positive sizes), points and orientations."""
    d = draw(st.sampled_from([2, 3]))
    p = draw(st.integers(1, 40))
    coord = st.integers(0, 60)
    lo = np.array(draw(st.lists(st.lists(coord, min_size=d, max_size=d), min_size=p, max_size=p)), np.int64)
    size = np.array(draw(st.lists(st.lists(st.integers(1, 30), min_size=d, max_size=d), min_size=p, max_size=p)), np.int64)
    e_n = draw(st.integers(1, 30))
    eps = np.array(draw(st.lists(st.lists(coord, min_size=d, max_size=d), min_size=e_n, max_size=e_n)), np.int64)
    item = np.array(draw(st.lists(st.integers(1, 40), min_size=d, max_size=d)), np.int64)
    return lo, lo + size, eps, orientations(item), draw(st.booleans())


@settings(max_examples=300, deadline=None)
@given(case=boxes_and_points())
def test_grid_kernel_gives_the_plain_kernels_moves_in_its_order(case):
    lo, hi, eps, orient, support = case
    assert _same(grid_moves_kernel(lo, hi, eps, orient, support), xp._moves_kernel(lo, hi, eps, orient, support))


def _instance(dim: int, n: int, side: int, seed: int) -> np.ndarray:
    return generate_set(check_generator("cut", dim, n, side, None, None), dim, n, 1, np.random.default_rng(seed))[0]


@pytest.mark.parametrize(
    ("dim", "n", "side", "beam", "support"),
    [(3, 150, 30, 1, True), (3, 120, 200, 3, True), (3, 150, 40, 1, False), (2, 200, 100, 1, True), (2, 150, 60, 4, False)],
)
def test_ep_packs_as_without_the_grid(monkeypatch, dim, n, side, beam, support):
    """Whole packings, beam search included, with the grid from the first item and without it at all."""
    items = _instance(dim, n, side, seed=n + side)
    order = xp.item_orders(items, 4, 0)[3]  # a noisy order: not only the sorted ones
    monkeypatch.setattr(xp, "GRID_MIN_PLACED", 10**9)
    plain = xp.ep_pack(items, order, beam=beam, support=support)
    monkeypatch.setattr(xp, "GRID_MIN_PLACED", 1)
    assert _same(xp.ep_pack(items, order, beam=beam, support=support), plain)


def test_solve_with_the_grid_is_the_plain_solve(monkeypatch):
    """``--method ep`` as ``solve`` runs it (three starts, the Lego floor): same packing, same winning start."""
    items = _instance(3, 80, 20, seed=5)
    opts = SolveOptions(starts=3)
    monkeypatch.setattr(xp, "GRID_MIN_PLACED", 10**9)
    plain = xp.solve(items, 3, opts)
    monkeypatch.setattr(xp, "GRID_MIN_PLACED", 1)
    grid = xp.solve(items, 3, opts)
    assert _same((grid.positions, grid.sizes), (plain.positions, plain.sizes)) and grid.extra == plain.extra

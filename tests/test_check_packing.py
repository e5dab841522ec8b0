"""The independent feasibility check: the same verdicts and messages as comparing every pair, in near-linear time."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.envs.geometry import MAX_LISTED_OVERLAPS, check_packing


def _reference(items: np.ndarray, pos: np.ndarray, siz: np.ndarray, support: bool) -> list[str]:
    """The check as first written: every pair of items, every candidate support (quadratic, obviously right)."""
    errors: list[str] = []
    for i in range(len(items)):
        if sorted(siz[i].tolist()) != sorted(items[i].tolist()):
            errors.append(f"item {i}: size {siz[i].tolist()} is not a rotation of {items[i].tolist()}")
    lo, hi = pos, pos + siz
    n, d = items.shape
    for i in range(n):
        for j in range(i + 1, n):
            if np.all(lo[i] < hi[j]) and np.all(lo[j] < hi[i]):
                errors.append(f"items {i} and {j} overlap")
    if support:
        g = d - 1
        for i in range(n):
            if lo[i, g] == 0:
                continue
            centre2 = 2 * lo[i, :g] + siz[i, :g]
            ok = any(
                j != i and hi[j, g] == lo[i, g] and np.all(2 * lo[j, :g] <= centre2) and np.all(centre2 <= 2 * hi[j, :g])
                for j in range(n)
            )
            if not ok:
                errors.append(f"item {i} at {lo[i].tolist()} has no support under its centre of gravity")
    return errors


@st.composite
def boxes(draw):
    """Small random boxes at random corners: overlaps, touching faces, floating and supported items."""
    dim = draw(st.sampled_from([2, 3]))
    n = draw(st.integers(1, 12))
    side = st.integers(1, 4)
    coord = st.integers(0, 6)
    items = np.array(draw(st.lists(st.lists(side, min_size=dim, max_size=dim), min_size=n, max_size=n)), np.int64)
    pos = np.array(draw(st.lists(st.lists(coord, min_size=dim, max_size=dim), min_size=n, max_size=n)), np.int64)
    flips = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    siz = np.array([row[::-1] if f else row for row, f in zip(items.tolist(), flips)], np.int64)
    return items, pos, siz, draw(st.booleans())


@settings(max_examples=400, deadline=None)
@given(boxes())
def test_same_messages_as_comparing_every_pair(case):
    items, pos, siz, support = case
    assert check_packing(items, pos, siz, support=support) == _reference(items, pos, siz, support)


def _grid(dim: int, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Unit items filling a box: a feasible packing with ``prod(shape)`` items, each resting on the one below."""
    pos = np.stack(np.meshgrid(*[np.arange(k) for k in shape], indexing="ij"), axis=-1).reshape(-1, dim)
    return np.ones_like(pos), pos


@pytest.mark.parametrize("dim, shape", [(2, (200, 100)), (3, (30, 30, 22))])
def test_a_large_feasible_packing_is_checked_quickly(dim, shape):
    """20,000 items: comparing every pair took minutes (5,000 items: 37 s); the sweep takes about a second."""
    items, pos = _grid(dim, shape)
    t0 = time.perf_counter()
    assert check_packing(items, pos, items.copy()) == []
    assert time.perf_counter() - t0 < 20


def test_overlaps_of_a_degenerate_packing_are_listed_up_to_a_bound():
    items = np.ones((3000, 2), np.int64)
    errors = check_packing(items, np.zeros_like(items), items.copy(), support=False)
    assert errors[0] == "items 0 and 1 overlap"
    assert len(errors) == MAX_LISTED_OVERLAPS

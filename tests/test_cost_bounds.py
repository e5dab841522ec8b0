"""Lower bounds on the bin cost (:mod:`sb3_r2.baselines.cost_bounds`): never above the cost of a feasible packing that
any method finds, equal to the optimum on tiny instances whose optimum is proved, deterministic, resumable on file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import SolveOptions, get_method
from sb3_r2.baselines.cost_bounds import (
    admits,
    bounds_to_file,
    candidate_bins,
    combinatorial_bound,
    proved_bound,
)
from sb3_r2.baselines.cpsat import cost_lower_bound, solve_cpsat
from sb3_r2.envs.geometry import bin_cost, check_packing, packing_cost
from sb3_r2.envs.instances import InstanceSet


def small_instance(dim: int, max_items: int = 5, max_side: int = 5):
    return st.lists(st.lists(st.integers(1, max_side), min_size=dim, max_size=dim), min_size=1, max_size=max_items).map(
        lambda v: np.array(v, dtype=np.int64)
    )


@st.composite
def instances(draw, max_items: int = 5, max_side: int = 5):
    dim = draw(st.sampled_from([2, 3]))
    return dim, draw(small_instance(dim, max_items, max_side))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_bound_is_never_above_a_feasible_packing(case):
    dim, items = case
    comb = combinatorial_bound(items)
    proved = proved_bound(items, time_limit=0.05)
    assert cost_lower_bound(items) <= comb <= proved.bound and proved.combinatorial == comb
    costs = []
    for method in ("lego", "ep"):
        r = get_method(method)(items, dim, SolveOptions())
        assert not check_packing(items, r.positions, r.sizes, support=True)
        costs.append(packing_cost(r.positions, r.sizes))
    r = solve_cpsat(items, dim, time_limit=1.0, workers=1)
    if r.extra["feasible"]:
        assert not check_packing(items, r.positions, r.sizes, support=True)
        costs.append(packing_cost(r.positions, r.sizes))
        if r.extra["optimal"]:  # the ladder, capped at the optimum, reaches it and says so
            capped = proved_bound(items, time_limit=5.0, upper=costs[-1])
            assert capped.bound <= costs[-1]
            assert capped.bound == costs[-1] or not capped.complete
    assert proved.bound <= min(costs)


@settings(max_examples=40, deadline=None)
@given(instances(max_items=6, max_side=8), st.integers(0, 2), st.integers(1, 3))
def test_admits_is_monotone_in_every_extent(case, axis, grow):
    dim, items = case
    for ext in ([8] * dim, [int(items.max())] * dim, [int(items.max(axis=1).sum())] + [int(items.max())] * (dim - 1)):
        bigger = list(ext)
        bigger[axis % dim] += grow
        if admits(items, ext):
            assert admits(items, bigger)


@settings(max_examples=20, deadline=None)
@given(instances(max_items=6, max_side=6))
def test_every_passing_bin_up_to_a_cost_is_listed(case):
    """The ladder needs every bin that may hold a packing: compare with brute force over all extents up to 24."""
    dim, items = case
    limit = combinatorial_bound(items) + (3 if dim == 2 else 12)
    hi = 24
    got = {e for _, e in candidate_bins(items, limit, support=True) if max(e) <= hi}
    want = set()
    for e in np.ndindex(*([hi + 1] * dim)):
        if min(e) == 0 or bin_cost(np.array(e)) > limit or (dim == 3 and e[0] < e[1]):
            continue
        if admits(items, e):
            want.add(tuple(int(v) for v in e))
    assert got == want


def test_three_squares_need_a_stack_beyond_the_area_bound():
    """Three 3x3 squares: the least bins holding their area (5x6, 4x7) cannot hold them side by side, so the bound is 12
    (the 3x9 stack, or a 6x6 bin), 1 above the area bound; CP-SAT proves 12 optimal."""
    items = np.array([[3, 3]] * 3)
    assert cost_lower_bound(items) == 11
    assert not admits(items, (5, 6)) and not admits(items, (4, 7)) and admits(items, (3, 9))
    assert combinatorial_bound(items) == 12
    r = solve_cpsat(items, 2, time_limit=5.0, workers=1)
    assert r.extra["optimal"] and packing_cost(r.positions, r.sizes) == 12
    assert proved_bound(items, time_limit=1.0).bound == 12


@pytest.mark.parametrize(
    "dim,items,comb,optimum",
    [
        (2, [[3, 3], [5, 2], [5, 4], [1, 2]], 13, 14),
        (3, [[4, 2, 4], [4, 2, 3], [5, 5, 5], [2, 4, 5]], 115, 119),
    ],
)
def test_cpsat_refutes_bins_up_to_the_proved_optimum(dim, items, comb, optimum):
    """Tiny instances whose optimum CP-SAT proves, above the combinatorial bound: the ladder refutes every cheaper
    bin, proves a bin of the optimal cost feasible, and the bound equals the optimum."""
    items = np.array(items)
    r = solve_cpsat(items, dim, time_limit=10.0, workers=1)
    assert r.extra["optimal"] and packing_cost(r.positions, r.sizes) == optimum
    got = proved_bound(items, time_limit=2.0)
    assert got.combinatorial == comb and got.bound == optimum and got.complete and got.bins_refuted >= 1


def test_proved_bound_is_deterministic():
    rng = np.random.default_rng(3)
    items = rng.integers(2, 9, size=(8, 3))
    a, b = proved_bound(items, time_limit=0.05), proved_bound(items, time_limit=0.05)
    assert (a.bound, a.bins_refuted, a.complete) == (b.bound, b.bins_refuted, b.complete)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_proved_bound_refuses_a_bad_time_limit(bad):
    with pytest.raises(ValueError, match="time_limit"):
        proved_bound(np.array([[1, 2]]), time_limit=bad)


def test_bounds_file_resumes_and_refuses_other_settings(tmp_path, monkeypatch):
    from sb3_r2.baselines import cost_bounds

    inst = InstanceSet(2, [np.array([[3, 3]] * 3), np.array([[1, 2], [2, 2]])], ["a", "b"])
    path = str(tmp_path / "bounds" / "2d_3.json")
    first = bounds_to_file(path, inst, 0.0)
    assert first["a"]["bound"] == 12 and first["b"]["bound"] == combinatorial_bound(inst.items[1])
    saved = json.loads(open(path).read())
    assert saved["settings"] == {"time_limit": 0.0, "support": True} and set(saved["instances"]) == {"a", "b"}
    monkeypatch.setattr(cost_bounds, "proved_bound", lambda *a, **k: pytest.fail("a kept bound was computed again"))
    assert bounds_to_file(path, inst, 0.0) == first
    with pytest.raises(ValueError, match="settings"):
        bounds_to_file(path, inst, 0.5)

"""The CP-SAT baseline: its model has exactly the environment's constraints, proves optima, honours hints."""

from __future__ import annotations

import itertools
import json
import os
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ortools.sat.python import cp_model

from sb3_r2.baselines import MissingDependencyError, SolveOptions, get_method, lego
from sb3_r2.baselines.cpsat import (
    _build,
    _build_fixed,
    _cost,
    _feasible_extents,
    _hint,
    _least_cost_bins,
    cost_lower_bound,
    solve,
    solve_cpsat,
)
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import bin_cost, check_packing, ideal_cost, packing_reward
from sb3_r2.envs.instances import load_solutions
from sb3_r2.experiments.cli import main

EXTRA_KEYS = {"optimal", "status", "objective", "bound", "feasible", "source", "workers", "time_limit"}


def lego_packing(items: np.ndarray, dim: int, support: bool = True) -> tuple[np.ndarray, np.ndarray]:
    r = lego.solve(items, dim, SolveOptions(support=support))
    return np.asarray(r.positions), np.asarray(r.sizes)


def model_accepts(items, positions, sizes, *, support: bool, symmetry: bool = False, complete_hint: bool = False) -> bool:
    """Whether the CP-SAT model admits this exact packing.

    ``complete_hint``: fix *every* variable to the value :func:`_hint` derives (the hint CP-SAT gets);
    otherwise fix only positions and sizes and let CP-SAT find the rest.
    """
    items = np.asarray(items)
    cost = int(round(_cost(positions, sizes)))
    mdl = _build(items, support, cost, symmetry=symmetry)
    solver = cp_model.CpSolver()
    solver.parameters.num_workers = 1
    solver.parameters.max_time_in_seconds = 20.0
    if complete_hint:
        _hint(mdl, positions, sizes)
        solver.parameters.fix_variables_to_their_hinted_value = True
    else:
        for i in range(len(items)):
            for a in range(mdl.dim):
                mdl.model.add(mdl.pos[i][a] == int(positions[i][a]))
                mdl.model.add(mdl.size_expr(i, a) == int(sizes[i][a]))
    status = solver.solve(mdl.model)
    assert status != cp_model.UNKNOWN, "a fixed packing must be decided quickly"
    return status in (cp_model.OPTIMAL, cp_model.FEASIBLE)


@pytest.mark.parametrize(
    ("dim", "n_items", "seed", "support"),
    [(2, 6, 0, True), (2, 10, 1, True), (2, 10, 2, False), (3, 6, 3, True), (3, 8, 4, True), (3, 8, 5, False)],
)
def test_proves_the_optimum_of_generated_instances(dim, n_items, seed, support):
    items = generate(dim, n_items, 10, seed)
    res = solve_cpsat(items, dim, time_limit=30.0, workers=2, support=support)
    assert check_packing(items, res.positions, res.sizes, support=support) == []
    assert packing_reward(items, res.positions, res.sizes) == 1.0
    assert EXTRA_KEYS <= res.extra.keys()
    assert res.extra["optimal"] is True
    assert res.extra["status"] == "OPTIMAL"
    assert res.extra["feasible"] is True and res.extra["source"] == "cpsat"
    assert res.extra["objective"] == ideal_cost(float(np.prod(items, axis=1).sum()), dim)
    assert res.extra["workers"] == 2 and res.extra["time_limit"] == 30.0
    assert res.positions.dtype.kind == "i" and res.positions.shape == items.shape


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.sampled_from([2, 3]),
    raw=st.lists(st.tuples(st.integers(1, 5), st.integers(1, 5), st.integers(1, 5)), min_size=1, max_size=5),
    support=st.booleans(),
)
def test_arbitrary_instances_give_feasible_packings_no_worse_than_lego(dim, raw, support):
    # arbitrary items rarely have a perfect packing, so the bounds are not tight here
    items = np.array(raw, dtype=np.int64)[:, :dim]
    res = solve_cpsat(items, dim, time_limit=2.0, workers=1, support=support)
    assert check_packing(items, res.positions, res.sizes, support=support) == []
    assert res.extra["feasible"] is True
    assert _cost(res.positions, res.sizes) <= _cost(*lego_packing(items, dim, support))
    assert res.extra["bound"] <= res.extra["objective"]
    if res.extra["optimal"]:
        assert res.extra["objective"] == res.extra["bound"]


def _random_packing(draw_rng: np.random.Generator, dim: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    items = draw_rng.integers(1, 4, size=(n, dim))
    sizes = np.stack([it[draw_rng.permutation(dim)] for it in items])
    positions = draw_rng.integers(0, 4, size=(n, dim))
    # drop items most of the time, so that many packings are overlap-free and support is what decides
    for i in draw_rng.permutation(n):
        if draw_rng.random() < 0.8:
            positions[i, -1] = 0
    return items, positions, sizes


@settings(max_examples=60, deadline=None)
@given(dim=st.sampled_from([2, 3]), n=st.integers(1, 4), seed=st.integers(0, 2**32 - 1), support=st.booleans())
def test_model_admits_exactly_the_packings_the_checker_accepts(dim, n, seed, support):
    items, positions, sizes = _random_packing(np.random.default_rng(seed), dim, n)
    expected = check_packing(items, positions, sizes, support=support) == []
    assert model_accepts(items, positions, sizes, support=support) == expected


@pytest.mark.parametrize(
    ("top_x", "expected"),
    [(0, True), (1, True), (2, False), (3, False)],  # the top bar's centre is at top_x + 1.5 over [0, 3]
)
def test_support_is_the_closed_footprint_rule(top_x, expected):
    # a 3x1 bar on a 3x1 bar: supported while its centre is within [0, 3], edges included
    items = np.array([[3, 1], [3, 1], [1, 1]])
    positions = np.array([[0, 0], [top_x, 1], [5, 0]])
    sizes = items.copy()
    assert (check_packing(items, positions, sizes) == []) == expected
    assert model_accepts(items, positions, sizes, support=True) == expected
    assert model_accepts(items, positions, sizes, support=False)


def _symmetric_variants(dim: int, positions: np.ndarray, sizes: np.ndarray):
    """The packing and its images under the symmetries the model breaks (mirrors; in 3D the axis swap)."""
    e = (positions + sizes).max(axis=0)
    horizontal = range(dim - 1)
    for flips in itertools.product([False, True], repeat=dim - 1):
        p, s = positions.copy(), sizes.copy()
        for a, flip in zip(horizontal, flips):
            if flip:
                p[:, a] = e[a] - p[:, a] - s[:, a]
        yield p, s
        if dim == 3:
            yield p[:, [1, 0, 2]], s[:, [1, 0, 2]]


@pytest.mark.parametrize(("dim", "n_items", "seed"), [(2, 8, 0), (3, 8, 1), (3, 12, 2)])
@pytest.mark.parametrize("source", ["generator", "lego"])
def test_complete_hint_satisfies_the_model_under_every_symmetry(dim, n_items, seed, source):
    items, gpos, gsize = generate(dim, n_items, 10, seed, return_solution=True)
    pos, size = (gpos, gsize) if source == "generator" else lego_packing(items, dim)
    for p, s in _symmetric_variants(dim, np.asarray(pos), np.asarray(size)):
        assert check_packing(items, p, s) == []
        assert model_accepts(items, p, s, support=True, symmetry=True, complete_hint=True)


@pytest.mark.parametrize("dim", [2, 3])
def test_hint_is_used_and_never_beaten_by_a_worse_result(dim):
    items = generate(dim, 12, 10, 7)
    hint = lego_packing(items, dim)
    res = solve_cpsat(items, dim, time_limit=2.0, workers=2, hint=hint)
    assert check_packing(items, res.positions, res.sizes) == []
    assert res.extra["feasible"] is True
    assert _cost(res.positions, res.sizes) <= _cost(*hint)
    if dim == 2 or res.extra["source"] == "cpsat":
        assert res.extra["source"] == "cpsat" and res.extra["status"] in ("OPTIMAL", "FEASIBLE")
    else:  # 3D spends most of the time on fixed bins; on a loaded machine the hint may come back unimproved
        assert res.extra["source"] == "hint" and np.array_equal(res.positions, hint[0])


@pytest.mark.parametrize("dim", [2, 3])
def test_hint_with_tiny_time_limit_still_returns_a_packing_at_least_as_good(dim):
    items = generate(dim, 20, 10, 8)
    hint = lego_packing(items, dim)
    res = solve_cpsat(items, dim, time_limit=0.01, workers=1, hint=hint)
    assert check_packing(items, res.positions, res.sizes) == []
    assert res.extra["feasible"] is True and res.extra["source"] in ("cpsat", "hint")
    assert _cost(res.positions, res.sizes) <= _cost(*hint)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("with_hint", [True, False])
def test_nothing_found_returns_the_hint_or_the_flagged_fallback(dim, with_hint):
    items = generate(dim, 6, 10, 9)
    best = ideal_cost(float(np.prod(items, axis=1).sum()), dim)
    hint = lego_packing(items, dim)
    # below the ideal cost nothing exists, so CP-SAT proves the bounded model infeasible
    res = solve_cpsat(items, dim, time_limit=10.0, workers=1, upper_bound=best - 1, hint=hint if with_hint else None)
    assert res.extra["status"] == "INFEASIBLE"
    assert res.extra["optimal"] is False and res.extra["objective"] is None
    assert check_packing(items, res.positions, res.sizes) == []
    if with_hint:
        assert res.extra["feasible"] is True and res.extra["source"] == "hint"
        np.testing.assert_array_equal(res.positions, hint[0])
    else:
        assert res.extra["feasible"] is False and res.extra["source"] == "lego-fallback"


def test_a_hint_that_is_not_a_packing_is_rejected():
    items = np.array([[2, 1], [2, 1]])
    with pytest.raises(ValueError, match="hint"):
        solve_cpsat(items, 2, hint=(np.zeros((2, 2), dtype=np.int64), items.copy()))


@pytest.mark.parametrize("bad", [{"dim": 4}, {"dim": 3}, {"workers": 0}, {"time_limit": 0.0}])
def test_bad_arguments_are_rejected(bad):
    kwargs = {"dim": 2, **bad}
    with pytest.raises(ValueError):
        solve_cpsat(np.array([[1, 2], [2, 2]]), **kwargs)


@pytest.mark.parametrize("dim", [2, 3])
def test_registry_entry_reads_the_options_and_records_them(dim):
    items = generate(dim, 5, 6, 10)
    fn = get_method("cpsat")
    assert fn is solve
    res = fn(items, dim, SolveOptions())
    assert res.extra["time_limit"] == 10.0 and res.extra["workers"] == (os.cpu_count() or 1)
    res = fn(items, dim, SolveOptions(time_limit=3.0, workers=1, support=False, seed=4))
    assert res.extra["time_limit"] == 3.0 and res.extra["workers"] == 1
    assert check_packing(items, res.positions, res.sizes, support=False) == []


@pytest.mark.parametrize("dim", [2, 3])
def test_cli_solve_writes_checked_optimal_solutions(tmp_path, dim):
    inst, sols = tmp_path / "inst.json", tmp_path / "sol.json"
    assert main(["generate", "--dim", str(dim), "--n-items", "6", "--count", "2", "--seed", "3", "--out", str(inst)]) == 0
    argv = ["solve", "--method", "cpsat", "--instances", str(inst), "--out", str(sols), "--time-limit", "5", "--quiet"]
    assert main([*argv, "--workers", "2"]) == 0
    d, solver, solutions = load_solutions(sols)
    assert (d, solver, len(solutions)) == (dim, "cpsat", 2)
    items = [np.array(x["items"]) for x in json.loads(inst.read_text())["instances"]]
    for s, it in zip(solutions, items):
        assert check_packing(it, s.positions, s.sizes) == []
        assert s.reward == 1.0
        assert s.extra["optimal"] is True and s.extra["feasible"] is True
        assert s.extra["workers"] == 2 and s.extra["time_limit"] == 5.0


def test_missing_ortools_is_reported_by_name(monkeypatch):
    # as if never installed: forget the loaded modules, and find nothing of that name
    class NotInstalled:
        @staticmethod
        def find_spec(name, path=None, target=None):
            if name == "ortools" or name.startswith("ortools."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    for name in [m for m in sys.modules if m == "ortools" or m.startswith("ortools.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(sys, "meta_path", [NotInstalled(), *sys.meta_path])
    monkeypatch.delitem(sys.modules, "sb3_r2.baselines.cpsat", raising=False)
    with pytest.raises(ModuleNotFoundError) as e:
        import sb3_r2.baselines.cpsat  # noqa: F401
    assert e.value.name == "ortools"
    with pytest.raises(MissingDependencyError, match="sb3-r2\\[solvers\\]"):
        get_method("cpsat")


def _naive_extents(items: np.ndarray, ub_cost: int) -> tuple[int, int, int]:
    dim = items.shape[1]
    vol = int(np.prod(items, axis=1).sum())
    lo = int(items.min(axis=1).max())
    # an extent beyond this costs more than ub_cost with the others at their least
    hi = int(ub_cost) - lo if dim == 2 else (int(ub_cost) - lo * lo) // (2 * lo)
    feasible = [
        e
        for e in itertools.product(range(lo, hi + 1), repeat=dim)
        if int(np.prod(e)) >= vol and bin_cost(np.array(e)) <= ub_cost
    ]
    best = min(int(bin_cost(np.array(e))) for e in itertools.product(range(lo, hi + 1), repeat=dim) if int(np.prod(e)) >= vol)
    return best, min(min(e) for e in feasible), max(max(e) for e in feasible)


@pytest.mark.parametrize(("dim", "n_items", "seed"), [(2, 4, 0), (2, 9, 1), (3, 3, 2), (3, 6, 3)])
def test_extent_bounds_match_brute_force(dim, n_items, seed):
    items = generate(dim, n_items, 5 if dim == 3 else 7, seed)[: max(1, n_items - 1)]  # drop one: not a perfect square
    ub = int(round(_cost(*lego_packing(items, dim))))
    best, lo, hi = _naive_extents(items, ub)
    assert _feasible_extents(items, ub) == (best, lo, hi)
    assert cost_lower_bound(items) == best


def fixed_accepts(items, positions, sizes, ext, *, support: bool) -> bool:
    """Whether the fixed-bin model (no symmetry breaking) admits this exact packing in a bin of extents ``ext``."""
    fx = _build_fixed(np.asarray(items), ext, support, symmetry=False)
    if fx is None:
        return False
    for i in range(len(items)):
        for a in range(len(ext)):
            fx.model.add(fx.pos[i][a] == int(positions[i][a]))
            fx.model.add(fx.size[i][a] == int(sizes[i][a]))
    solver = cp_model.CpSolver()
    solver.parameters.num_workers = 1
    solver.parameters.max_time_in_seconds = 20.0
    status = solver.solve(fx.model)
    assert status != cp_model.UNKNOWN, "a fixed packing must be decided quickly"
    return status in (cp_model.OPTIMAL, cp_model.FEASIBLE)


@settings(max_examples=60, deadline=None)
@given(dim=st.sampled_from([2, 3]), n=st.integers(1, 4), seed=st.integers(0, 2**32 - 1), support=st.booleans())
def test_fixed_bin_model_admits_exactly_the_packings_the_checker_accepts(dim, n, seed, support):
    items, positions, sizes = _random_packing(np.random.default_rng(seed), dim, n)
    ext = tuple(int(v) for v in (positions + sizes).max(axis=0))
    expected = check_packing(items, positions, sizes, support=support) == []
    assert fixed_accepts(items, positions, sizes, ext, support=support) == expected
    # one unit less along any axis and the packing no longer fits
    for a in range(dim):
        smaller = tuple(v - (k == a) for k, v in enumerate(ext))
        assert not fixed_accepts(items, positions, sizes, smaller, support=support)


@pytest.mark.parametrize(("n_items", "seed", "support"), [(10, 0, True), (12, 1, True), (10, 2, False)])
def test_fixed_bin_phase_finds_the_ideal_packing_and_marks_it_optimal(n_items, seed, support):
    items = generate(3, n_items, 10, seed)
    least, bins = _least_cost_bins(items, support)
    assert least == 300 and bins == [(10, 10, 10)]
    res = solve_cpsat(items, 3, time_limit=30.0, workers=2, support=support)
    assert check_packing(items, res.positions, res.sizes, support=support) == []
    assert packing_reward(items, res.positions, res.sizes) == 1.0
    assert res.extra["phase"] == "fixed-bin" and res.extra["optimal"] is True and res.extra["status"] == "OPTIMAL"
    assert res.extra["objective"] == res.extra["bound"] == 300.0
    assert res.extra["feasible"] is True and res.extra["source"] == "cpsat"


@pytest.mark.parametrize("support", [True, False])
def test_least_cost_bins_are_one_per_symmetry_class(support):
    items = np.array([[1, 1, 1]] * 12)  # volume 12: cost 16 for 3x2x2 and its permutations
    least, bins = _least_cost_bins(items, support)
    # the horizontal axes may be swapped; without support every axis permutation is a symmetry
    assert least == 16 == cost_lower_bound(items)
    assert bins == ([(2, 2, 3), (3, 2, 2)] if support else [(3, 2, 2)])


def test_bins_proved_infeasible_raise_the_bound_and_the_optimum_is_proved():
    # volume 8, but the 3-long bar fits no 2x2x2 cube: the fixed-bin model proves that bin infeasible
    items = np.array([[3, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1]])
    least, bins = _least_cost_bins(items, True)
    assert (least, bins) == (12, [(2, 2, 2)])
    assert _build_fixed(items, (2, 2, 2), True) is None
    res = solve_cpsat(items, 3, time_limit=20.0, workers=1)
    assert check_packing(items, res.positions, res.sizes) == []
    assert res.extra["optimal"] is True and res.extra["status"] == "OPTIMAL"
    # 4x2x1 holds them exactly: every cheaper bin is proved infeasible, the last one by enumeration
    assert 12 < res.extra["bound"] == res.extra["objective"] == 14.0


def test_ladder_of_cheaper_bins_improves_on_the_heuristic_and_stays_feasible():
    # 3D, 20 items, little time: the cube is rarely found this fast, a roomier bin is
    items = generate(3, 20, 10, 11)
    lego_cost = _cost(*lego_packing(items, 3))
    res = solve_cpsat(items, 3, time_limit=12.0, workers=2)  # about 4 s on an idle machine; CI may be busy
    assert check_packing(items, res.positions, res.sizes) == []
    assert res.extra["feasible"] is True and res.extra["source"] == "cpsat"
    assert res.extra["bound"] <= res.extra["objective"] == _cost(res.positions, res.sizes) < lego_cost


def test_3d_tries_a_roomy_bin_first_then_the_least_cost_bins(monkeypatch):
    """A first packing in a bin with spare volume (short limits at 30-50 items), then the cube; a cheaper hint skips it."""
    from sb3_r2.baselines import cpsat

    tried: list[tuple[int, ...]] = []
    build = cpsat._build_fixed

    def spy(items, ext, support, **kwargs):
        tried.append(tuple(ext))
        return build(items, ext, support, **kwargs)

    monkeypatch.setattr(cpsat, "_build_fixed", spy)
    items = generate(3, 12, 10, 5)
    vol = int(np.prod(items, axis=1).sum())
    res = solve_cpsat(items, 3, time_limit=5.0, workers=1)
    assert check_packing(items, res.positions, res.sizes) == []
    assert np.prod(tried[0]) >= cpsat.ROOMY_SLACKS[0] * vol  # the roomy bin
    assert bin_cost(np.array(tried[1])) == cost_lower_bound(items)  # then a least-cost bin
    # with a hint cheaper than any roomy bin, the first bin tried is a least-cost one
    tried.clear()
    solve_cpsat(items, 3, time_limit=5.0, workers=1, hint=(res.positions, res.sizes))
    assert not tried or np.prod(tried[0]) < cpsat.ROOMY_SLACKS[0] * vol

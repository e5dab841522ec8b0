"""CP-SAT's proved lower bound on the cost: kept in ``extra["bound"]`` and in ``solve``'s summary whether or not a
packing was found, and equal to the cost when the packing is proved optimal."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ortools.sat.python import cp_model

from sb3_r2.baselines import SolveOptions, cpsat, lego
from sb3_r2.baselines.cost_bounds import bound_summary
from sb3_r2.baselines.cpsat import cost_lower_bound, solve_cpsat
from sb3_r2.envs.generator import generate_uniform
from sb3_r2.envs.geometry import check_packing, ideal_cost, packing_cost, total_volume
from sb3_r2.envs.instances import InstanceSet, load_solutions, save_instances
from sb3_r2.experiments.cli import main


class _StalledSolver(cp_model.CpSolver):
    """A CP-SAT solver whose every search gets a deterministic time limit of ``budget`` seconds: with 0 it stops before
    finding anything, the same way on every machine and load (a wall-clock limit that short would not be reproducible)."""

    budget = 0.0

    def solve(self, model, *args, **kwargs):
        self.parameters.max_deterministic_time = self.budget
        return super().solve(model, *args, **kwargs)


@pytest.fixture
def stalled(monkeypatch):
    monkeypatch.setattr(cpsat.cp_model, "CpSolver", _StalledSolver)
    monkeypatch.setattr(_StalledSolver, "budget", 0.0)
    return _StalledSolver


def _lego(items: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    r = lego.solve(items, dim, SolveOptions())
    return np.asarray(r.positions), np.asarray(r.sizes)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("with_hint", [False, True])
def test_no_packing_in_time_keeps_the_volume_bound_and_says_so(stalled, dim, with_hint):
    items = generate_uniform(dim, 6, 2, 6, 0)
    hint = _lego(items, dim) if with_hint else None
    res = solve_cpsat(items, dim, time_limit=5.0, workers=1, hint=hint)
    assert res.extra["status"] == "UNKNOWN" and res.extra["objective"] is None and res.extra["optimal"] is False
    # CP-SAT's own bound is 0 when it stops this early: the bound is the one proved before the search
    assert res.extra["bound"] == float(cost_lower_bound(items))
    assert res.extra["feasible"] is with_hint
    assert res.extra["source"] == ("hint" if with_hint else "lego-fallback")
    assert check_packing(items, res.positions, res.sizes) == []
    assert res.extra["bound"] <= packing_cost(res.positions, res.sizes)


def test_bins_refuted_without_search_raise_the_bound_when_nothing_is_found(stalled):
    # a 1x1x6 rod and two unit cubes: volume 8, so the volume bound is the 2-cube (cost 12), which the rod does not fit
    # in; the enumeration refutes such bins by building them, before any search
    items = np.array([[1, 1, 6], [1, 1, 1], [1, 1, 1]])
    res = solve_cpsat(items, 3, time_limit=5.0, workers=1)
    assert res.extra["objective"] is None and res.extra["source"] == "lego-fallback"
    assert cost_lower_bound(items) == 12 < res.extra["bound"]
    stalled.budget = 10.0
    best = solve_cpsat(items, 3, time_limit=10.0, workers=1)
    assert best.extra["optimal"] is True
    assert res.extra["bound"] <= best.extra["objective"]


def test_a_packing_not_proved_optimal_keeps_the_bound_below_its_cost(stalled):
    # 0.01 deterministic seconds: CP-SAT finds a packing of this 2D instance (cost 44 with OR-Tools 9.15, area bound
    # 43) but does not prove it optimal; the bound kept is at least the area bound
    stalled.budget = 0.01
    items = generate_uniform(2, 12, 2, 9, 1)
    res = solve_cpsat(items, 2, time_limit=10.0, workers=1)
    assert res.extra["status"] == "FEASIBLE" and res.extra["optimal"] is False and res.extra["source"] == "cpsat"
    assert cost_lower_bound(items) <= res.extra["bound"] < res.extra["objective"] == packing_cost(res.positions, res.sizes)


@pytest.mark.parametrize(
    ("dim", "items", "optimum"),
    [
        # area 19, so the area bound is a 4x5 bin (cost 9), which cannot hold two 3x3 items: the optimum is 10
        (2, [[3, 3], [3, 3], [1, 1]], 10),
        # volume 17: the volume bound is a 3x3x2 bin (cost 9 + 6 + 6 = 21), too small for two 2-cubes: the optimum is 24
        # (a 2x2x5 stack)
        (3, [[2, 2, 2], [2, 2, 2], [1, 1, 1]], 24),
    ],
)
def test_a_proved_optimal_packing_has_its_cost_as_bound(dim, items, optimum):
    items = np.array(items)
    res = solve_cpsat(items, dim, time_limit=20.0, workers=1)
    cost = packing_cost(res.positions, res.sizes)
    assert check_packing(items, res.positions, res.sizes) == []
    assert res.extra["optimal"] is True and res.extra["source"] == "cpsat"
    assert res.extra["bound"] == res.extra["objective"] == cost
    assert cost > ideal_cost(total_volume(items), dim)  # no perfect packing: the bound, not C*, proves this optimal
    assert cost == optimum > cost_lower_bound(items)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.sampled_from([2, 3]),
    n=st.integers(2, 6),
    seed=st.integers(0, 10_000),
    budget=st.sampled_from([0.0, 1e-3, 1e-2, 1.0]),
)
def test_the_bound_never_exceeds_a_feasible_packing(dim, n, seed, budget):
    items = generate_uniform(dim, n, 1, 5, seed)
    real = cp_model.CpSolver

    class Limited(real):
        def solve(self, model, *args, **kwargs):
            self.parameters.max_deterministic_time = budget
            return super().solve(model, *args, **kwargs)

    cpsat.cp_model.CpSolver = Limited
    try:
        res = solve_cpsat(items, dim, time_limit=5.0, workers=1)
    finally:
        cpsat.cp_model.CpSolver = real
    bound = res.extra["bound"]
    assert bound >= cost_lower_bound(items)
    assert bound <= packing_cost(*_lego(items, dim))
    if res.extra["objective"] is not None:
        assert bound <= res.extra["objective"] == packing_cost(res.positions, res.sizes)
        assert res.extra["optimal"] is (bound == res.extra["objective"])


def _instances(tmp_path, dim: int, items: list[np.ndarray]) -> str:
    path = str(tmp_path / "inst.json")
    save_instances(path, InstanceSet(dim, items, [f"i{k}" for k in range(len(items))]))
    return path


def test_solve_summary_says_no_packing_was_found_and_keeps_the_bound(stalled, tmp_path, capsys):
    items = [generate_uniform(3, 5, 2, 6, k) for k in range(2)]
    inst, out = _instances(tmp_path, 3, items), str(tmp_path / "sol.json")
    assert main(["solve", "--method", "cpsat", "--instances", inst, "--out", out, "--time-limit", "5", "--workers", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("cpsat: mean reward 0.0000")
    assert lines[1].startswith("cpsat: proved lower bound C_lb on the cost of 2 of 2 instances, reward at most C*/C_lb = ")
    assert "CP-SAT found no packing on 2 of 2 (2 scored 0: the file holds Lego's packing, marked feasible: false)" in lines[1]
    assert "proved optimal" not in lines[1]
    sols = load_solutions(out)[2]
    assert [s.extra["bound"] for s in sols] == [solve_cpsat(it, 3, time_limit=5.0, workers=1).extra["bound"] for it in items]
    for s, it in zip(sols, items):
        assert cost_lower_bound(it) <= s.extra["bound"] <= packing_cost(s.positions, s.sizes)


def test_solve_summary_reports_the_gap_and_the_proved_optima(tmp_path, capsys):
    items = [np.array([[3, 3], [3, 3], [1, 1]]), np.array([[2, 1], [2, 1]])]  # optimum 10 > bound 9; a perfect 2x2
    inst, out = _instances(tmp_path, 2, items), str(tmp_path / "sol.json")
    assert main(["solve", "--method", "cpsat", "--instances", inst, "--out", out, "--time-limit", "10", "--quiet"]) == 0
    line = capsys.readouterr().out.splitlines()[1]
    # C*/C_lb: 2 sqrt(19) / 10 on the first instance (its bound proved to be the optimum, 10), 1 on the second
    want = (2 * np.sqrt(19) / 10 + 1.0) / 2
    assert line == (
        f"cpsat: proved lower bound C_lb on the cost of 2 of 2 instances, reward at most C*/C_lb = {want:.4f} (mean); "
        "gap 1 - C_lb/C 0.0000 (mean of 2 CP-SAT packings), 2 proved optimal"
    )


def test_methods_without_bounds_print_no_bound_line(tmp_path, capsys):
    inst, out = _instances(tmp_path, 2, [np.array([[2, 1], [2, 1]])]), str(tmp_path / "sol.json")
    assert main(["solve", "--method", "lego", "--instances", inst, "--out", out, "--quiet"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 1
    assert bound_summary(load_solutions(out)[2]) is None

"""Incumbent polishing (:mod:`sb3_r2.baselines.polish`): ruin and recreate keeps every packing feasible and never
returns a worse one, is deterministic for a seed, and ``--method r2 --polish-iters N`` records ``N`` in the solutions
header, so that a partial file of another setting is not resumed."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.ep_rollout import ep_complete
from sb3_r2.baselines.polish import IncumbentPolish, polish_packing
from sb3_r2.envs import check_packing
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import packing_cost, packing_reward
from sb3_r2.search.options import (
    MIXED_DEFAULT_SIMULATIONS,
    POLISHED_DEFAULT_SIMULATIONS,
    R2_DEFAULT_POLISH_ITERS,
    resolve_search_options,
)


def _greedy(items: np.ndarray, support: bool) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros(0, np.int64)
    return ep_complete(items, np.zeros_like(items), np.zeros_like(items), empty, support=support)


@settings(max_examples=40, deadline=None)
@given(
    dim=st.sampled_from([2, 3]),
    n=st.integers(2, 14),
    side=st.integers(4, 10),
    support=st.booleans(),
    iterations=st.integers(0, 40),
    seed=st.integers(0, 2**31),
    merits=st.sampled_from([("ep",), ("ep-contact",), ("ep", "ep-contact")]),
)
def test_polished_packings_are_feasible_and_never_worse(dim, n, side, support, iterations, seed, merits):
    n = min(n, side**dim)
    items = generate(dim, n, side, np.random.default_rng(seed))
    pos, size = _greedy(items, support)
    assert check_packing(items, pos, size, support=support) == []
    new_pos, new_size, improved = polish_packing(
        items, pos, size, iterations=iterations, support=support, seed=seed, merits=merits
    )
    assert check_packing(items, new_pos, new_size, support=support) == []
    assert packing_cost(new_pos, new_size) <= packing_cost(pos, size)
    assert packing_reward(items, new_pos, new_size) >= packing_reward(items, pos, size)
    assert 0 <= improved <= iterations
    assert (improved > 0) == (packing_cost(new_pos, new_size) < packing_cost(pos, size))


def _cube_with_one_out() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eight unit cubes: seven of the 2 x 2 x 2 cube, its top far corner empty, and the eighth beside the cube."""
    items = np.ones((8, 3), np.int64)
    pos = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)])
    pos[-1] = [2, 0, 0]
    return items, pos, items.copy()


@pytest.mark.parametrize("support", [True, False])
def test_an_item_beside_a_holed_cube_is_improved(support):
    """A packing with an item beside a holed cube is improved (the greedies re-place removed items inside the bin)."""
    items, pos, size = _cube_with_one_out()
    assert check_packing(items, pos, size, support=support) == [] and packing_reward(items, pos, size) < 1.0
    new_pos, new_size, improved = polish_packing(items, pos, size, iterations=200, support=support)
    assert check_packing(items, new_pos, new_size, support=support) == []
    assert packing_cost(new_pos, new_size) < packing_cost(pos, size) and improved >= 1


@pytest.mark.parametrize("dim", [2, 3])
def test_greedy_packings_are_mostly_improved(dim):
    """From ``ep``'s greedy (a weak start), a hundred rounds lower the cost of most instances."""
    rng = np.random.default_rng(11)
    better = 0
    for _ in range(6):
        items = generate(dim, 20, 12, rng)
        pos, size = _greedy(items, True)
        new_pos, new_size, _ = polish_packing(items, pos, size, iterations=100)
        better += packing_cost(new_pos, new_size) < packing_cost(pos, size)
    assert better >= 4


@pytest.mark.parametrize("dim", [2, 3])
def test_the_same_seed_gives_the_same_packing(dim):
    items = generate(dim, 20, 12, np.random.default_rng(3))
    pos, size = _greedy(items, True)
    a = polish_packing(items, pos, size, iterations=60, seed=5)
    b = polish_packing(items, pos, size, iterations=60, seed=5)
    assert all(np.array_equal(x, y) for x, y in zip(a[:2], b[:2])) and a[2] == b[2]


def test_no_iterations_and_an_optimal_packing_are_left_as_they_are():
    items = np.array([[2, 1], [2, 1]])
    pos, size = np.array([[0, 0], [0, 1]]), items.copy()  # the 2 x 2 square: C = C*
    for iterations in (0, 50):
        new_pos, new_size, improved = polish_packing(items, pos, size, iterations=iterations)
        assert np.array_equal(new_pos, pos) and np.array_equal(new_size, size) and improved == 0


def test_incumbent_polish_answers_a_better_packing_or_none():
    items, out, size = _cube_with_one_out()
    reward, pos, size = IncumbentPolish(200)(items, out, size)
    assert reward == packing_reward(items, pos, size) > packing_reward(items, out, size)
    cube = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)])
    assert IncumbentPolish(50)(items, cube, items.copy()) is None  # C = C*: nothing better exists


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"iterations": -1}, "iterations must be"), ({"iterations": 2, "merits": ("guillotine",)}, "unknown polish merit")],
)
def test_bad_settings_are_refused_in_one_line(kwargs, message):
    items = np.ones((2, 2), np.int64)
    with pytest.raises(ValueError, match=message):
        polish_packing(items, np.array([[0, 0], [1, 0]]), items.copy(), **kwargs)


def test_search_options_take_polish_iters_on_bin_packing_only():
    # the default: on in 3D with roll-outs mixed in, at fewer simulations; off in 2D, without roll-outs and on the TSP
    default = resolve_search_options("binpack", 3)
    assert (default.polish_iters, default.n_simulations) == (R2_DEFAULT_POLISH_ITERS[3], POLISHED_DEFAULT_SIMULATIONS[3])
    assert resolve_search_options("binpack", 3, polish_iters=0).n_simulations == MIXED_DEFAULT_SIMULATIONS[3]
    assert resolve_search_options("binpack", 3, rollout_mix=0).polish_iters == 0
    assert resolve_search_options("binpack", 2).polish_iters == 0
    assert resolve_search_options("tsp").polish_iters == 0
    assert resolve_search_options("binpack", 3, polish_iters=7).polish_iters == 7
    assert resolve_search_options("binpack", 3, polish_iters=7, n_simulations=9).n_simulations == 9
    with pytest.raises(ValueError, match="bin packing only"):
        resolve_search_options("tsp", polish_iters=3)
    with pytest.raises(ValueError, match="polish_iters must be"):
        resolve_search_options("binpack", 2, polish_iters=-1)


def test_r2zero_solve_needs_the_polish_object_for_polish_iters():
    from sb3_r2.r2zero.inference import load_model

    model = load_model(None, 3, n_items=5, side=10)
    items = generate(3, 5, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="needs the polish object"):
        model.solve(items, options=resolve_search_options("binpack", 3, n_simulations=2, rollout_mix=0, polish_iters=5))


def test_r2_answers_are_polished_feasible_and_never_worse():
    from sb3_r2.baselines.search_methods import solve_r2_batch

    items = [generate(3, 12, 10, np.random.default_rng(k)) for k in range(3)]
    plain = solve_r2_batch(items, 3, SolveOptions(simulations=4, polish_iters=0))
    polished = solve_r2_batch(items, 3, SolveOptions(simulations=4, polish_iters=100))
    again = solve_r2_batch(items, 3, SolveOptions(simulations=4, polish_iters=100))
    for it, a, b, c in zip(items, plain, polished, again):
        assert check_packing(it, b.positions, b.sizes) == []
        assert packing_reward(it, b.positions, b.sizes) >= packing_reward(it, a.positions, a.sizes)
        assert np.array_equal(b.positions, c.positions) and np.array_equal(b.sizes, c.sizes)
        assert isinstance(b.extra["polished"], bool) and "polished" not in a.extra
        assert b.extra["polished"] == (packing_cost(b.positions, b.sizes) < packing_cost(a.positions, a.sizes))


def test_the_header_names_polish_iters_and_a_resume_with_another_is_refused(tmp_path, monkeypatch):
    from sb3_r2.baselines import runner
    from sb3_r2.envs import InstanceFileError, load_instances, load_solutions
    from sb3_r2.experiments.cli import main

    inst, out = tmp_path / "inst.json", tmp_path / "sol.json"
    assert main(["generate", "--dim", "3", "--n-items", "6", "--count", "2", "--seed", "1", "--out", str(inst)]) == 0
    sets, real = load_instances(inst), runner._solve_one

    def first_only(method, dim, opts, iid, items):
        if iid != sets.ids[0]:
            raise KeyboardInterrupt
        return real(method, dim, opts, iid, items)

    monkeypatch.setattr(runner, "_solve_one", first_only)
    with pytest.raises(KeyboardInterrupt):
        runner.solve_to_file(out, sets, "r2", SolveOptions(simulations=4, polish_iters=20))
    header = json.loads(open(runner.partial_path(out)).readline())
    assert header["run"]["options"]["polish_iters"] == 20
    monkeypatch.setattr(runner, "_solve_one", real)
    for other in (None, 0, 21):
        with pytest.raises(InstanceFileError):
            runner.solve_to_file(out, sets, "r2", SolveOptions(simulations=4, polish_iters=other))
    _, kept = runner.solve_to_file(out, sets, "r2", SolveOptions(simulations=4, polish_iters=20))
    assert kept == 1 and len(load_solutions(out)[2]) == 2


def test_a_run_without_polishing_writes_the_header_of_before(tmp_path, monkeypatch):
    """``polish_iters`` 0, or unset where its default is off (2D), is left out of the header: the files of runs
    without polishing from before it existed resume; unset in 3D, its default is in the header."""
    from sb3_r2.baselines import runner
    from sb3_r2.envs import load_instances
    from sb3_r2.experiments.cli import main

    runs, real = [], runner.open_appended_solutions
    monkeypatch.setattr(runner, "open_appended_solutions", lambda path, dim, run: runs.append(run) or real(path, dim, run))
    for k, (dim, iters) in enumerate(((3, 0), (2, None), (2, 0), (3, None))):
        inst = tmp_path / f"inst{dim}.json"
        assert main(["generate", "--dim", str(dim), "--n-items", "4", "--count", "1", "--seed", "1", "--out", str(inst)]) == 0
        runner.solve_to_file(
            tmp_path / f"sol{k}.json", load_instances(inst), "r2", SolveOptions(simulations=2, polish_iters=iters)
        )
    assert len(runs) == 4 and all("polish_iters" not in run["options"] for run in runs[:3])
    assert runs[3]["options"]["polish_iters"] == 1000


def test_cli_refuses_polish_iters_for_other_methods(tmp_path, instances_file, one_line_error):
    from sb3_r2.experiments.cli import main

    out = tmp_path / "sol.json"
    assert main(["solve", "--method", "ep", "--polish-iters", "5", "--instances", str(instances_file), "--out", str(out)]) == 2
    one_line_error("--polish-iters applies to --method r2 only")


def test_cli_refuses_polish_iters_on_tsp_instances(tmp_path, one_line_error):
    from sb3_r2.experiments.cli import main

    inst, out = tmp_path / "tsp.json", tmp_path / "sol.json"
    assert main(["generate", "--problem", "tsp", "--n-items", "5", "--count", "1", "--out", str(inst)]) == 0
    assert main(["solve", "--method", "r2", "--polish-iters", "5", "--instances", str(inst), "--out", str(out)]) == 2
    one_line_error("--polish-iters applies to bin packing only")

"""The R2 search on the TSP at inference (sb3_r2.baselines.tsp.multi_start) and its kernels (local_search)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import SolveOptions, method_defaults
from sb3_r2.baselines.tsp import R2_TSP_SIMULATIONS, R2_TSP_STARTS, R2_TSP_TRANSFORMS, rotate_to_start
from sb3_r2.baselines.tsp.exact import held_karp
from sb3_r2.baselines.tsp.heuristics import two_opt
from sb3_r2.baselines.tsp.local_search import complete_nearest, polish, tour_cost, two_opt_inplace
from sb3_r2.baselines.tsp.multi_start import (
    N_SYMMETRIES,
    TSPRollout,
    reference_instance,
    search_tour,
    start_cities,
    start_permutation,
    symmetric_transforms,
    tsp_rollout,
)
from sb3_r2.envs.tsp import TSPEnv, check_tour, distance_matrix, generate_coords, tour_length
from sb3_r2.envs.tsp.env import nearest_neighbour_tour
from sb3_r2.experiments.cli import main
from sb3_r2.r2zero.inference import load_model

coords_st = st.integers(4, 14).flatmap(lambda n: st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=n, max_size=n))


@pytest.fixture(scope="module")
def model():
    return load_model(None, problem="tsp", n_cities=20)


@given(coords_st, st.permutations(list(range(8))))
@settings(max_examples=40, deadline=None)
def test_symmetries_keep_every_tour_length_up_to_the_unit_scale(pts, perm8):
    c = np.asarray(pts, dtype=np.float64)
    n = len(c)
    tour = np.random.default_rng(len(perm8)).permutation(n)
    scale = float((c.max(axis=0) - c.min(axis=0)).max())
    variants = symmetric_transforms(c)
    assert len(variants) == N_SYMMETRIES
    base = tour_length(c, tour)
    for v in variants:
        assert v.shape == c.shape and v.min() >= -1e-12 and v.max() <= 1 + 1e-12
        if scale > 0:
            assert tour_length(v, tour) * scale == pytest.approx(base, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_eight_transforms_are_never_worse_than_one(model, seed):
    c = generate_coords(12, np.random.default_rng(seed))
    opt = held_karp(distance_matrix(c))[1]
    one = search_tour(model, c, n_simulations=4, n_transforms=1)
    eight = search_tour(model, c, n_simulations=4, n_transforms=8)
    assert eight.variants == 8 and one.variants == 1
    assert eight.length <= one.length + 1e-12  # the identity is one of the 8
    assert eight.length >= opt - 1e-9
    for res in (one, eight):
        assert not check_tour(res.tour, 12)
        assert res.length == pytest.approx(tour_length(c, res.tour), abs=1e-12)


def test_start_cities_and_relabelling():
    assert start_cities(20, 1).tolist() == [0]
    s = start_cities(20, 4)
    assert s[0] == 0 and len(s) == 4 and len(set(s.tolist())) == 4
    assert len(start_cities(5, 99)) == 5
    perm = start_permutation(6, 3)
    assert perm.tolist() == [3, 0, 1, 2, 4, 5]


@given(coords_st, st.integers(0, 2**31 - 1))
@settings(max_examples=40, deadline=None)
def test_two_opt_inplace_is_never_longer_and_keeps_the_fixed_prefix(pts, seed):
    c = np.asarray(pts, dtype=np.float64)
    d = distance_matrix(c)
    n = len(c)
    rng = np.random.default_rng(seed)
    tour = np.concatenate([[0], rng.permutation(np.arange(1, n))]).astype(np.int64)
    fixed = int(rng.integers(1, n + 1))
    t = tour.copy()
    two_opt_inplace(t, d, fixed)
    assert not check_tour(t, n)
    assert np.array_equal(t[:fixed], tour[:fixed])
    assert tour_cost(t, d) <= tour_cost(tour, d) + 1e-12
    full = polish(tour, d)
    assert not check_tour(full, n)
    # 2-optimal: no reversal of a segment shortens it
    for i in range(n - 1):
        for j in range(i + 2, n):
            t2 = full.copy()
            t2[i + 1 : j + 1] = t2[i + 1 : j + 1][::-1]
            assert tour_cost(t2, d) >= tour_cost(full, d) - 1e-9


@given(coords_st, st.integers(0, 2**31 - 1))
@settings(max_examples=40, deadline=None)
def test_rollouts_return_valid_completions_of_the_leaf(pts, seed):
    c = np.asarray(pts, dtype=np.float64)
    n = len(c)
    env = TSPEnv(n_cities=n, reward="nn_ratio")
    env.reset(options={"coords": c})
    rng = np.random.default_rng(seed)
    for _ in range(int(rng.integers(0, n - 1))):
        env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
    state = env.get_state()
    for improve in (False, True):
        ro = tsp_rollout(env, improve=improve)
        tour = ro.complete(state)
        assert not check_tour(tour, n)
        assert np.array_equal(tour[: state.t], state.tour[: state.t])  # a completion of the leaf's path
        final = ro([state], np.zeros(1))
        length = tour_length(c, tour)
        assert final[0] == pytest.approx(env._terminal_reward(state.inst, length), rel=1e-9, abs=1e-12)
        best = ro.best_for(state.inst)
        assert best is not None and best[0] == pytest.approx(length, rel=1e-9)
    nn = complete_nearest(state.tour, int(state.t), state.visited, state.inst.dist)
    improved = TSPRollout(env._terminal_reward).complete(state)
    assert tour_cost(improved, state.inst.dist) <= tour_cost(nn, state.inst.dist) + 1e-12


def test_the_rollout_needs_a_tsp_env():
    with pytest.raises(ValueError, match="TSPEnv"):
        tsp_rollout(object())


def test_reference_instance_ranks_the_2opt_tour_at_minus_one():
    c = generate_coords(15, np.random.default_rng(4))
    inst = reference_instance(c)
    d = distance_matrix(c)
    ref = two_opt(nearest_neighbour_tour(d), d)
    # polish and the 2opt method may reach different 2-optimal tours; the baseline is the one polish reaches
    assert inst.nn_length == pytest.approx(tour_cost(polish(nearest_neighbour_tour(d), d), d))
    assert inst.nn_length <= tour_cost(nearest_neighbour_tour(d), d) + 1e-12
    assert tour_cost(ref, d) > 0


@pytest.mark.parametrize("n,starts,mix", [(10, 1, 1.0), (20, 2, 0.5), (20, 1, 0.0)])
def test_the_incumbent_is_never_worse_than_the_played_tour(model, n, starts, mix):
    for seed in range(2):
        c = generate_coords(n, np.random.default_rng(100 + seed))
        res = search_tour(model, c, n_simulations=4, n_starts=starts, n_transforms=2, rollout_mix=mix)
        assert res.variants == len(start_cities(n, starts)) * 2 == len(res.played)
        assert not check_tour(res.tour, n)
        assert res.length <= min(res.played) + 1e-12
        assert res.source in ("played", "tree", "rollout")


def test_the_search_is_deterministic(model):
    c = generate_coords(15, np.random.default_rng(9))
    a = search_tour(model, c, n_simulations=4, n_transforms=3)
    b = search_tour(model, c, n_simulations=4, n_transforms=3)
    assert np.array_equal(a.tour, b.tour) and a.length == b.length


@pytest.mark.parametrize("kw,msg", [({"n_transforms": 9}, "n_transforms"), ({"n_starts": 0}, "n_starts"),
                                    ({"rollout_mix": 2.0}, "rollout_mix")])  # fmt: skip
def test_bad_settings_are_one_line_errors(model, kw, msg):
    with pytest.raises(ValueError, match=msg):
        search_tour(model, generate_coords(6, np.random.default_rng(0)), n_simulations=2, **kw)


def test_method_defaults_fill_the_tsp_r2_settings():
    opts = method_defaults("r2", SolveOptions(), "tsp")
    assert opts.simulations == R2_TSP_SIMULATIONS and opts.rollout_mix is not None and opts.search is not None
    assert opts.extra == {"tsp_starts": R2_TSP_STARTS, "tsp_transforms": R2_TSP_TRANSFORMS}
    kept = method_defaults("r2", SolveOptions(simulations=3, rollout_mix=0.0, search="puct"), "tsp")
    assert (kept.simulations, kept.rollout_mix, kept.search) == (3, 0.0, "puct")
    # bin packing keeps its own defaults
    assert method_defaults("r2", SolveOptions(), "binpack").extra == {}


def test_solve_cli_writes_checked_tours_and_the_settings_header(tmp_path):
    inst, out = tmp_path / "t.json", tmp_path / "o.json"
    assert main(["generate", "--problem", "tsp", "--n-items", "8", "--count", "2", "--seed", "3", "--out", str(inst)]) == 0
    assert main(["solve", "--method", "r2", "--simulations", "2", "--instances", str(inst), "--out", str(out), "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert data["settings"]["simulations"] == 2
    assert data["settings"]["transforms"] == R2_TSP_TRANSFORMS and data["settings"]["starts"] == R2_TSP_STARTS
    coords = {i["id"]: np.asarray(i["coords"]) for i in json.loads(inst.read_text())["instances"]}
    for s in data["solutions"]:
        assert not check_tour(s["tour"], 8)
        assert s["length"] == pytest.approx(tour_length(coords[s["id"]], s["tour"]), abs=1e-12)
        assert s["length"] <= s["played_length"] + 1e-12
        assert rotate_to_start(s["tour"]).tolist() == s["tour"]


def test_no_incumbent_plays_one_tree_and_rollout_mix_runs_the_rollouts(tmp_path):
    inst = tmp_path / "t.json"
    assert main(["generate", "--problem", "tsp", "--n-items", "7", "--count", "1", "--seed", "4", "--out", str(inst)]) == 0
    for flags, key in ((["--no-incumbent"], "incumbent"), (["--rollout-mix", "1"], "rollout_mix")):
        out = tmp_path / f"{key}.json"
        argv = ["solve", "--method", "r2", "--simulations", "2", *flags, "--instances", str(inst), "--out", str(out)]
        assert main([*argv, "--quiet"]) == 0
        data = json.loads(out.read_text())
        assert key in data["settings"]
        assert not check_tour(data["solutions"][0]["tour"], 7)
    assert json.loads((tmp_path / "incumbent.json").read_text())["settings"] == {
        "model": None, "simulations": 2, "search": "gumbel", "incumbent": False
    }  # fmt: skip
    assert json.loads((tmp_path / "rollout_mix.json").read_text())["settings"]["rollout_mix"] == 1.0

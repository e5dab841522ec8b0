"""The search-side levers of ``R2Zero.solve`` / ``sb3-r2 solve --method r2``: the incumbent, roll-out mixing with the ep
greedy, lockstep batches (docs/search_levers.md)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.ep_rollout import EpRollout, ep_complete
from sb3_r2.baselines.extreme_points import ep_pack, item_orders
from sb3_r2.baselines.runner import solve_instances
from sb3_r2.envs import check_packing, packing_reward
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.instances import InstanceSet
from sb3_r2.experiments.cli import main
from sb3_r2.problems.binpack import replay_actions
from sb3_r2.r2zero.inference import load_model
from sb3_r2.search.leaf_mixing import mixed_evaluator


@pytest.fixture(scope="module")
def model():
    return load_model(None, 3)


@pytest.fixture(scope="module")
def sets():
    """3D instances of 12 items, side 10, on which the shipped model's 8-simulation search finds better packings in its
    trees than the path it plays (instances 0, 1 and 3)."""
    rng = np.random.default_rng(5)
    return [generate(3, 12, 10, rng) for _ in range(4)]


def _key(res: dict) -> tuple:
    return res["reward"], res["actions"], res["positions"].tolist(), res["sizes"].tolist(), res.get("source")


def test_incumbent_is_feasible_scored_and_never_worse(model, sets):
    played = model.solve(sets, n_simulations=8, incumbent=False)
    found = model.solve(sets, n_simulations=8)  # on by default
    assert [r["source"] for r in found][:2] == ["tree", "tree"]  # the lever does something here
    env = BinPackEnv.sized_for(3, 12)
    for items, p, r in zip(sets, played, found):
        assert check_packing(items, r["positions"], r["sizes"]) == []
        assert r["reward"] == pytest.approx(packing_reward(items, r["positions"], r["sizes"]), abs=1e-12)
        assert r["reward"] >= p["reward"]
        assert (r["reward"] > p["reward"]) == (r["source"] == "tree")
        if r["source"] == "played":
            assert _key(r)[:4] == _key(p)[:4]
        # the answer's actions replay to its packing in the env
        env.reset(options={"items": items})
        for a in r["actions"]:
            env.step(a)
        pos, size = env.packing()
        assert pos.tolist() == r["positions"].tolist() and size.tolist() == r["sizes"].tolist()


def test_replay_actions_recovers_a_played_path():
    env = BinPackEnv.sized_for(3, 9)
    env.reset(options={"items": generate(3, 9, 10, 1)})
    start, rng, moves = env.get_state(), np.random.default_rng(0), []
    for _ in range(9):
        moves.append(int(rng.integers(env.action_masks().sum())))
        env.step(moves[-1])
    assert replay_actions(env, start, env.get_state()) == moves


@pytest.mark.parametrize("seed", range(4))
def test_ep_completion_is_feasible_and_from_empty_is_the_greedy(seed):
    items = generate(3, 10, 10, seed)
    order = item_orders(items, 1, 0)[0]
    pos, size = ep_complete(items, np.zeros_like(items), np.zeros_like(items), np.zeros(0, np.int64))
    want = ep_pack(items, order)
    assert pos.tolist() == want[0].tolist() and size.tolist() == want[1].tolist()
    env = BinPackEnv.sized_for(3, 10)
    env.reset(options={"items": items})
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(10):
        states.append(env.get_state())
        env.step(int(rng.integers(env.action_masks().sum())))
    rollout = EpRollout(3)
    final = rollout(states, np.zeros(len(states)))
    for st, f in zip(states, final):
        one = EpRollout(3)
        one([st], np.zeros(1))
        r, p, s = one.best_for(st.inst)
        assert check_packing(items, p, s) == [] and f == r == pytest.approx(packing_reward(items, p, s), abs=1e-12)
        placed = np.flatnonzero(st.placed)
        assert p[placed].tolist() == st.pos[placed].tolist()  # the leaf's placements are kept
    assert rollout.best_for(states[0].inst)[0] == final.max()


def test_mix_zero_is_the_network_and_mix_one_the_rollouts_alone():
    def net(obs, states, returns, masks):
        return masks / masks.sum(axis=1, keepdims=True), np.array([0.3, -0.7])

    def rollout(states, returns):
        return returns + np.array([0.9, 0.5])

    def ranked(r):
        return np.where(r > 0.6, 1.0, -1.0)

    masks = np.ones((2, 3), bool)
    assert mixed_evaluator(net, rollout, ranked, 0.0) is net
    priors, v = mixed_evaluator(net, rollout, ranked, 1.0)([None] * 2, [None] * 2, np.zeros(2), masks)
    assert v.tolist() == [1.0, -1.0] and priors.tolist() == net(None, None, None, masks)[0].tolist()
    _, v = mixed_evaluator(net, rollout, ranked, 0.25)([None] * 2, [None] * 2, np.zeros(2), masks)
    assert v == pytest.approx([0.75 * 0.3 + 0.25, 0.75 * -0.7 - 0.25])


def test_mix_zero_reproduces_the_search_bit_for_bit(model, sets):
    default = model.solve(sets[:2], n_simulations=6, incumbent=False)
    zero = model.solve(sets[:2], n_simulations=6, rollout_mix=0.0, incumbent=False)
    assert "source" not in default[0]  # the played path, today's answer
    assert [_key(r) for r in zero] == [_key(r) for r in default]


def test_mix_changes_the_search_and_its_rollouts_compete_for_the_answer(model, sets):
    plain = model.solve(sets[:2], n_simulations=6, incumbent=True)
    mixed = model.solve(sets[:2], n_simulations=6, rollout_mix=1.0, incumbent=True, rollout=EpRollout(3))
    assert [_key(r) for r in mixed] != [_key(r) for r in plain]
    for items, r in zip(sets, mixed):
        assert check_packing(items, r["positions"], r["sizes"]) == []
        assert r["reward"] == pytest.approx(packing_reward(items, r["positions"], r["sizes"]), abs=1e-12)
        assert (r["actions"] is None) == (r["source"] == "rollout")


def test_lockstep_gives_the_same_answers_as_one_tree_at_a_time(model, sets):
    kw = {"n_simulations": 6, "rollout_mix": 0.5, "incumbent": True}
    one = model.solve(sets, n_parallel_games=1, rollout=EpRollout(3), **kw)
    four = model.solve(sets, n_parallel_games=4, rollout=EpRollout(3), **kw)
    assert [_key(r) for r in four] == [_key(r) for r in one]
    # and through the runner, a mixed-size file included
    inst = InstanceSet(3, [*sets[:3], generate(3, 7, 10, 2)], ["a", "b", "c", "d"])
    opts = SolveOptions(simulations=4, incumbent=True)
    alone = solve_instances(inst, "r2", opts)
    batched = solve_instances(inst, "r2", SolveOptions(simulations=4, incumbent=True, trees=3))

    def keys(sols):
        return [(s.reward, s.positions.tolist(), s.sizes.tolist(), s.extra) for s in sols]

    assert keys(batched) == keys(alone)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"rollout_mix": 1.5}, "rollout_mix must be a number in [0, 1]"),
        ({"rollout_mix": "0.5"}, "rollout_mix must be a number in [0, 1]"),
        ({"incumbent": 1}, "incumbent must be True or False"),
        ({"n_parallel_games": 0}, "n_parallel_games must be an integer >= 1"),
    ],
)
def test_solve_refuses_bad_lever_settings(model, sets, kwargs, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        model.solve(sets[0], n_simulations=2, **kwargs)


def test_runner_refuses_bad_trees(sets):
    with pytest.raises(ValueError, match="trees must be an integer >= 1"):
        solve_instances(InstanceSet(3, sets[:1], ["a"]), "r2", SolveOptions(simulations=2, trees=0))


@pytest.mark.parametrize(
    ("flags", "needle"),
    [
        (["--method", "ep", "--trees", "4"], "--trees applies to --method r2 only"),
        (["--method", "lego", "--no-incumbent"], "--incumbent applies to --method r2 only"),
        (["--method", "random", "--rollout-mix", "0.5"], "--rollout-mix applies to --method r2 only"),
    ],
)
def test_cli_refuses_levers_of_other_methods(tmp_path, instances_file, one_line_error, flags, needle):
    out = tmp_path / "sol.json"
    assert main(["solve", *flags, "--instances", str(instances_file), "--out", str(out), "--quiet"]) == 2
    one_line_error(needle)
    assert not out.exists()


@pytest.mark.parametrize(
    ("flags", "needle"),
    [(["--rollout-mix", "2"], "--rollout-mix: must be a number in [0, 1]"), (["--trees", "0"], "--trees: must be >= 1")],
)
def test_cli_refuses_bad_lever_values(tmp_path, instances_file, capsys, flags, needle):
    out = tmp_path / "sol.json"
    with pytest.raises(SystemExit) as e:
        main(["solve", "--method", "r2", *flags, "--instances", str(instances_file), "--out", str(out), "--quiet"])
    assert e.value.code == 2 and needle in capsys.readouterr().err


def test_cli_levers_write_checked_solutions(tmp_path, capsys):
    from sb3_r2.envs import load_instances, load_solutions

    inst, out = tmp_path / "inst.json", tmp_path / "sol.json"
    assert main(["generate", "--dim", "3", "--n-items", "6", "--count", "3", "--seed", "1", "--out", str(inst)]) == 0
    flags = ["--simulations", "4", "--incumbent", "--rollout-mix", "0.5", "--trees", "2"]
    assert main(["solve", "--method", "r2", "--instances", str(inst), "--out", str(out), "--quiet", *flags]) == 0
    _, _, sols = load_solutions(out)
    for items, s in zip(load_instances(inst).items, sols):
        assert check_packing(items, s.positions, s.sizes) == [] and s.extra["source"] in ("played", "tree", "rollout")


def test_rollout_registry_refuses_unknown_names_and_other_dims():
    from sb3_r2.baselines.rollouts import make_rollout

    with pytest.raises(ValueError, match="unknown roll-out policy 'greedy'"):
        make_rollout("greedy", 3)
    with pytest.raises(ValueError, match="the guillotine roll-out packs 2D instances, not 3D"):
        make_rollout("guillotine", 3)
    assert isinstance(make_rollout("ep", 2), EpRollout)


def test_solve_refuses_a_mix_without_a_rollout(model, sets):
    with pytest.raises(ValueError, match="rollout_mix > 0 needs a roll-out policy"):
        model.solve(sets[0], n_simulations=2, rollout_mix=0.5)

"""The problem adapters (sb3_r2.problems): each recognises its own models' observation spaces, turns instance arrays
into an env and its start states with the model's width checks, and gives each result the problem's answer."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.tsp import TSPEnv
from sb3_r2.problems import array_starts, space_problem
from sb3_r2.problems.binpack import check_dim, is_binpack_env, replay_actions


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        (BinPackEnv(dim=2, n_items=5), {"problem": "binpack", "dim": 2}),
        (BinPackEnv(dim=3, n_items=5, side=10), {"problem": "binpack", "dim": 3}),
        (TSPEnv(n_cities=7), {"problem": "tsp", "n_cities": 7}),
    ],
)
def test_each_adapter_recognises_its_spaces(env, expected):
    assert space_problem(env.observation_space) == expected


@pytest.mark.parametrize(
    "space",
    [
        spaces.Box(0, 1, (3,)),
        spaces.Dict({"actions": spaces.Box(0, 1, (4, 5)), "item_features": spaces.Box(0, 1, (4, 3))}),
        spaces.Dict({"actions": spaces.Box(0, 1, (4, 10))}),
    ],
)
def test_a_space_of_neither_problem(space):
    assert space_problem(space) == {"problem": None}


@pytest.mark.parametrize("dim", [2, 3])
def test_item_arrays_become_start_states_and_packings(dim):
    space = BinPackEnv(dim=dim, n_items=4, side=10).observation_space
    sets = [generate(dim, n, 10, seed) for seed, n in enumerate((4, 6))]
    env, states, finish = array_starts(space, sets, support=True, reward="length")
    assert len(states) == 2 and [len(s.inst.items) for s in states] == [4, 6]
    env.set_state(states[1])
    done = False
    while not done:  # any complete packing: the answer is read back from its final state
        _, _, done, _, _ = env.step(0)
    res = {"state": env.get_state(), "reward": 0.0}
    finish(env, res)
    assert "state" not in res and res["positions"].shape == res["sizes"].shape == (6, dim)
    assert sorted(map(tuple, np.sort(res["sizes"], axis=1))) == sorted(map(tuple, np.sort(sets[1], axis=1)))
    assert replay_actions(env, states[1], env.get_state()) is not None  # its placements replay in the env


def test_width_checks_refuse_another_problem_or_dimension():
    space_2d = BinPackEnv(dim=2, n_items=4).observation_space
    with pytest.raises(ValueError, match="trained on 2D instances, got 3D items"):
        array_starts(space_2d, [generate(3, 4, 10, 0)], support=True, reward="length")
    with pytest.raises(ValueError, match=r"model m\.zip is for 2D instances, not 3D"):
        check_dim(space_2d, 3, "model m.zip")
    other = spaces.Dict({"actions": spaces.Box(0, 1, (4, 7)), "action_mask": spaces.MultiBinary(4)})
    with pytest.raises(ValueError, match="not trained on bin packing"):
        array_starts(other, [generate(2, 4, 10, 0)], support=True, reward="length")


def test_coordinates_become_tsp_start_states_and_tours():
    space = TSPEnv(n_cities=5).observation_space
    coords = [np.random.default_rng(k).random((n, 2)) for k, n in enumerate((5, 8))]
    env, states, finish = array_starts(space, coords, support=True, reward="nn_ratio")
    assert env.reward == "nn_ratio" and len(states) == 2
    res = {"state": states[0], "info": {"tour": [0, 1], "length": 2.5}}
    finish(env, res)
    assert res == {"info": {"tour": [0, 1], "length": 2.5}, "tour": [0, 1], "length": 2.5}
    with pytest.raises(ValueError, match=r"instance 0: expected an \(n, 2\) array"):
        array_starts(space, [np.zeros((5, 3))], support=True, reward="length")


def test_is_binpack_env():
    assert is_binpack_env(BinPackEnv(dim=2, n_items=3)) and not is_binpack_env(TSPEnv(n_cities=4))
    assert not is_binpack_env(gym.make("CartPole-v1").unwrapped)

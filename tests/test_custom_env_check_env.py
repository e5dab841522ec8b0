"""The documented custom-env recipe (examples/r2zero_custom_env.py) passes SB3's and gymnasium's ``check_env``: its
``action_space.sample()`` draws legal moves (``MaskedDiscrete``, as the bin-packing envs have)."""

from __future__ import annotations

import importlib.util
import pathlib
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from sb3_r2 import R2Zero

ROOT = pathlib.Path(__file__).parents[1]


@pytest.fixture(scope="module")
def knapsack():
    spec = importlib.util.spec_from_file_location("r2zero_custom_env", ROOT / "examples" / "r2zero_custom_env.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("n_items", [3, 8, 12])
def test_sb3_and_gymnasium_check_env_pass(knapsack, n_items):
    for seed in range(5):  # SB3's checker steps random actions: every draw must be legal
        env = knapsack.KnapsackEnv(n_items)
        env.action_space.seed(seed)
        sb3_check_env(env, warn=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's notes on the unbounded Box, not failures
        gym_check_env(knapsack.KnapsackEnv(n_items), skip_render_check=True)


def test_random_play_with_sample_stays_legal(knapsack):
    env = knapsack.KnapsackEnv(10)
    env.action_space.seed(0)
    for seed in range(30):
        env.reset(seed=seed)
        done, steps = False, 0
        while not done:
            action = env.action_space.sample()
            assert env.action_masks()[action]
            _, reward, done, _, info = env.step(action)
            steps += 1
        assert 0 < reward <= 1 and steps >= 1
    mask = np.zeros(10, np.int8)
    mask[4] = 1
    assert env.action_space.sample(mask=mask) == 4  # an explicit mask works as in gymnasium


def test_a_model_of_the_masked_space_saves_plainly(knapsack, tmp_path):
    env = knapsack.KnapsackEnv(5)
    model = R2Zero("SetPolicy", env, n_simulations=2, episodes_per_iteration=2, n_parallel_games=2, device="cpu", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the space holds the env's bound method: it must not be pickled
        model.save(tmp_path / "m.zip")
    assert R2Zero.load(tmp_path / "m.zip", device="cpu").action_space.n == 5


def test_the_recipe_says_so():
    for doc in ("docs/r2zero.md", "README.md"):
        text = " ".join((ROOT / doc).read_text().split())
        assert "MaskedDiscrete" in text and "check_env" in text, doc

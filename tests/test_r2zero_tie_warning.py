"""R2Zero's own ranked-reward buffer warns of a coin-flip ranking as the wrappers do
(sb3_r2/common/ranked_reward_checks.py), e.g. when a TimeLimit cuts every game before its reward."""

from __future__ import annotations

import pickle
import warnings
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_r2 import R2Zero
from sb3_r2.common.ranked_reward_checks import TIE_MIN_VALUES, RankedRewardWarning, TiedThresholdWarning
from sb3_r2.r2zero.selfplay_iteration import SelfPlayIteration

th.set_num_threads(1)

TINY = {
    "n_simulations": 2,
    "episodes_per_iteration": 8,
    "n_parallel_games": 8,
    "gradient_steps": 1,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
}


def _learn(env_kwargs: dict, games: int, moves_per_game: int) -> tuple[R2Zero, list]:
    env = gym.make("sb3_r2:BinPack2D-v0", **env_kwargs)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        model = R2Zero("SetPolicy", env, seed=0, device="cpu", **TINY).learn(games * moves_per_game)
    return model, [w for w in rec if issubclass(w.category, RankedRewardWarning)]


def test_every_game_truncated_warns_once_and_names_the_time_limit():
    model, rec = _learn({"n_items": 10, "max_episode_steps": 3}, 2 * TIE_MIN_VALUES, 3)
    assert len(model.reward_buffer) >= 2 * TIE_MIN_VALUES and set(model.reward_buffer.values) == {0.0}
    assert [w.category for w in rec] == [TiedThresholdWarning]
    msg = str(rec[0].message)
    assert msg.startswith("R2Zero: 100% of the 20 returns") and "truncation" in msg and "max_episode_steps" in msg


def test_ranked_games_are_silent():
    model, rec = _learn({"n_items": 6}, TIE_MIN_VALUES + 12, 6)
    assert len(model.reward_buffer) >= TIE_MIN_VALUES
    assert not rec, [str(w.message) for w in rec]
    assert np.unique(model.reward_buffer.values).size > 3  # real returns to rank: the check had something to judge


@pytest.mark.parametrize("returns", [[0.0] * 9 + [0.5], [0.25, 0.25, 0.25, 0.5]])
def test_tied_returns_warn_without_a_time_limit(returns, monkeypatch):
    """Returns with too few values (a FrozenLake-like 0/1), not truncated: the other cause is named."""
    model = R2Zero("SetPolicy", gym.make("sb3_r2:BinPack2D-v0", n_items=4), seed=0, device="cpu", **TINY)

    class Game:
        def __init__(self, r):
            self.episode_return, self.length, self.info, self.extras = r, 4, {}, {}
            self.observations, self.masks, self.policy_targets = [], [], []

    model.start_time, model.ep_info_buffer, model.ep_success_buffer = 0, deque(maxlen=100), deque(maxlen=100)
    monkeypatch.setattr(model.replay_buffer, "add_game", lambda *a, **k: None)
    with pytest.warns(TiedThresholdWarning, match="too few distinct values") as rec:
        for k in range(3 * TIE_MIN_VALUES):
            model._rank_game(Game(returns[k % len(returns)]), SelfPlayIteration())
    assert [w.category for w in rec if issubclass(w.category, RankedRewardWarning)] == [TiedThresholdWarning]


def test_the_watch_is_not_saved(tmp_path):
    model, _ = _learn({"n_items": 10, "max_episode_steps": 3}, 8, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing pickled
        model.save(tmp_path / "m.zip")
    loaded = R2Zero.load(tmp_path / "m.zip", device="cpu")
    assert loaded._ranked_watch is not model._ranked_watch
    pickle.dumps(loaded._ranked_watch)  # plain state, in case a user pickles the whole model

"""Misuse of the ranked-reward wrappers gets one precise warning of each kind (sb3_r2/common/ranked_reward_checks.py):
no Monitor inside, a coin-flip ranking (most of the buffer ties the threshold), every episode truncated and unranked."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from sb3_r2 import RankedRewardWrapper, VecRankedReward
from sb3_r2.common.ranked_reward_checks import (
    TIE_MIN_VALUES,
    TRUNCATED_EPISODES,
    MissingMonitorWarning,
    RankedRewardWarning,
    TiedThresholdWarning,
    UnrankedTruncationWarning,
)


class Returns(gym.Env):
    """One-step episodes whose rewards cycle through ``returns``; ``None``: episodes that never terminate."""

    observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, returns: list[float] | None) -> None:
        self.returns, self._k = returns, -1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._k += 1
        return np.zeros(1, np.float32), {}

    def step(self, action):
        if self.returns is None:  # returns that differ between episodes, so that ranking them would work
            return np.zeros(1, np.float32), 0.01 * (self._k % 7), False, False, {}
        return np.zeros(1, np.float32), self.returns[self._k % len(self.returns)], True, False, {}


def play(env: gym.Env, episodes: int) -> None:
    env.reset(seed=0)
    for _ in range(episodes):
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(0)
            done = term or trunc
        env.reset()


def kinds(record) -> list[type]:
    return [w.category for w in record if issubclass(w.category, RankedRewardWarning)]


def test_no_monitor_inside_warns_once():
    with pytest.warns(MissingMonitorWarning, match=r"no Monitor inside.*RankedRewardWrapper\(Monitor\(env\)\)") as rec:
        play(RankedRewardWrapper(Returns([0.1, 0.5, 0.9])), 5)
    assert kinds(rec) == [MissingMonitorWarning]


@pytest.mark.parametrize(
    "inner", [lambda: Monitor(Returns([0.1, 0.5, 0.9])), lambda: gym.wrappers.TimeLimit(Monitor(Returns([0.2, 0.4])), 5)]
)
def test_well_built_wrappers_are_silent(inner):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankedRewardWarning)
        play(RankedRewardWrapper(inner(), buffer_size=50), 3 * TIE_MIN_VALUES)
        # ties at max_reward rank +1 without a coin: no warning even when every return is optimal
        play(RankedRewardWrapper(Monitor(Returns([1.0])), max_reward=1.0), 3 * TIE_MIN_VALUES)


@pytest.mark.parametrize("inner", ["Monitor", "RecordEpisodeStatistics"])
def test_record_episode_statistics_inside_is_not_a_monitor_for_sb3(inner):
    from stable_baselines3 import PPO

    stats = Monitor if inner == "Monitor" else gym.wrappers.RecordEpisodeStatistics
    env = RankedRewardWrapper(stats(Returns([0.2, 0.4, 0.6, 0.8])), seed=0)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu").learn(16)
    logged = {ep["r"] for ep in model.ep_info_buffer}  # what rollout/ep_rew_mean averages
    if inner == "Monitor":
        assert logged == {0.2, 0.4, 0.6, 0.8} and not kinds(rec)
    else:  # SB3 added its Monitor outside: the ranked +-1 are logged, and the wrapper says so
        assert logged <= {-1.0, 1.0}
        assert kinds(rec) == [MissingMonitorWarning]
        assert "RecordEpisodeStatistics" in str(rec[0].message) and "RankedRewardWrapper(Monitor(env))" in str(rec[0].message)


def test_bin_packing_through_the_wrapper_is_silent():
    env = RankedRewardWrapper(Monitor(gym.make("sb3_r2:BinPack2D-v0", n_items=4)), max_reward=1.0, seed=0)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankedRewardWarning)
        for _ in range(TIE_MIN_VALUES + 5):
            done = False
            while not done:
                _, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
                done = term or trunc
            env.reset()


def test_frozen_lake_like_returns_warn_of_the_coin():
    # 0/1 returns, one success in ten: the 75th percentile is 0 and nine returns in ten tie it
    env = RankedRewardWrapper(Monitor(Returns([0.0] * 9 + [1.0])), max_reward=1.0, seed=0)
    with pytest.warns(TiedThresholdWarning, match=r"9\d% of the \d+ returns in the buffer equal the threshold 0") as rec:
        play(env, TIE_MIN_VALUES - 1)
        assert not kinds(rec)  # too few returns to judge yet
        play(env, 3 * TIE_MIN_VALUES)
    assert kinds(rec) == [TiedThresholdWarning]


def test_real_frozen_lake_warns_of_the_coin():
    env = RankedRewardWrapper(Monitor(gym.make("FrozenLake-v1")), max_reward=1.0, seed=0)
    env.action_space.seed(0)
    env.reset(seed=0)
    with pytest.warns(TiedThresholdWarning):
        for _ in range(2 * TIE_MIN_VALUES):
            done = False
            while not done:
                _, _, term, trunc, _ = env.step(env.action_space.sample())
                done = term or trunc
            env.reset()


@pytest.mark.parametrize("rank_truncated", [False, True])
def test_all_truncated_and_unranked_warns(rank_truncated):
    env = RankedRewardWrapper(Monitor(TimeLimit(Returns(None), 3)), rank_truncated=rank_truncated)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        play(env, TRUNCATED_EPISODES - 1)
        assert not kinds(rec)
        play(env, 2 * TRUNCATED_EPISODES)
    if rank_truncated:
        assert not kinds(rec)
    else:
        assert kinds(rec) == [UnrankedTruncationWarning] and "rank_truncated=True" in str(rec[0].message)
        assert len(env.buffer) == 0


def test_vec_wrapper_warns_the_same_way():
    def make(returns):
        return DummyVecEnv([lambda: TimeLimit(Returns(returns), 2)] * 2)

    with pytest.warns(MissingMonitorWarning, match=r"no VecMonitor inside.*VecRankedReward\(VecMonitor\(env\)\)"):
        venv = VecRankedReward(make([0.5, 0.6]))
        venv.reset()
        venv.step(np.zeros(2, int))
    venv = VecRankedReward(VecMonitor(make(None)), rank_truncated=False)
    venv.reset()
    with pytest.warns(UnrankedTruncationWarning) as rec:
        for _ in range(2 * TRUNCATED_EPISODES):
            venv.step(np.zeros(2, int))
    assert kinds(rec) == [UnrankedTruncationWarning]
    venv = VecRankedReward(VecMonitor(make([0.0, 0.0, 0.0, 1.0])), max_reward=1.0)
    venv.reset()
    with pytest.warns(TiedThresholdWarning):
        for _ in range(TIE_MIN_VALUES):
            venv.step(np.zeros(2, int))

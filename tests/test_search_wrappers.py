"""Wrappers around a searchable env: TimeLimit is part of the search, transparent wrappers are silent, every other
wrapper that self-play and solve bypass gets one warning naming it (sb3_r2/search/search_wrappers.py)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import FilterObservation, RecordEpisodeStatistics, TimeLimit, TransformReward
from stable_baselines3.common.monitor import Monitor

from sb3_r2 import R2Zero
from sb3_r2.common.ranked_reward import RankedRewardWrapper
from sb3_r2.envs import BinPackEnv
from sb3_r2.search.mcts import as_simulator
from sb3_r2.search.search_wrappers import BypassedWrapperWarning, TimedState, TimeLimitSimulator

TINY = {
    "n_simulations": 4,
    "episodes_per_iteration": 4,
    "n_parallel_games": 4,
    "gradient_steps": 2,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
    "seed": 0,
    "device": "cpu",
}


def test_time_limit_ends_self_play_games():
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=5, max_episode_steps=2)
    model = R2Zero("SetPolicy", env, **TINY)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BypassedWrapperWarning)  # TimeLimit is honoured, not bypassed
        model.learn(16)
    assert isinstance(model._sim, TimeLimitSimulator) and model._sim.max_episode_steps == 2
    assert [ep["l"] for ep in model.ep_info_buffer] == [2] * 8
    assert all(len(game[0]) == 2 for game in model.replay_buffer.games)
    # truncated before the last item: the env's reward of those steps, 0
    assert all(ep["r"] == 0.0 for ep in model.ep_info_buffer)


def test_solve_honours_the_remaining_steps_of_a_wrapped_env():
    model = R2Zero("SetPolicy", gym.make("sb3_r2:BinPack2D-v0", n_items=5), **TINY)
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=5, max_episode_steps=3)
    obs, _ = env.reset(seed=0)
    env.step(int(np.flatnonzero(obs["action_mask"])[0]))  # one of the three steps is spent
    out = model.solve(env, n_simulations=4)
    assert len(out["actions"]) == 2 and out["info"]["TimeLimit.truncated"] and out["reward"] == 0.0


def test_time_limit_states_are_self_contained():
    base = BinPackEnv(dim=2, n_items=4)
    sim = TimeLimitSimulator(base, 2)
    sim.reset(seed=0)
    start = sim.get_state()
    assert start == TimedState(base.get_state(), 0)
    _, _, term, trunc, _ = sim.step(0)
    assert not (term or trunc)
    one = sim.get_state()
    _, r, term, trunc, info = sim.step(0)
    assert trunc and not term and r == 0.0 and info["TimeLimit.truncated"]
    sim.set_state(start)  # another game's count does not leak into this one
    assert not any(sim.step(0)[2:4])
    sim.set_state(one)
    assert sim.step(0)[3]
    with pytest.raises(TypeError, match="TimedState"):
        sim.set_state(base.get_state())
    assert not hasattr(sim, "random_playout")  # a roll-out must step through the limit


def test_nested_time_limits_take_the_earliest_end():
    env = TimeLimit(TimeLimit(BinPackEnv(dim=2, n_items=5), 4), 10)
    env.reset(seed=0)
    sim = as_simulator(env)
    assert isinstance(sim, TimeLimitSimulator) and sim.max_episode_steps == 4


@pytest.mark.parametrize(
    "wrap",
    [
        lambda e: e,
        Monitor,
        RecordEpisodeStatistics,
        lambda e: Monitor(TimeLimit(e, 3)),
        lambda e: FilterObservation(e, ["actions", "action_mask"]),
    ],
    ids=["make", "monitor", "episode-statistics", "time-limit", "filter-unread-keys"],
)
def test_transparent_wrappers_do_not_warn(wrap):
    env = wrap(gym.make("sb3_r2:BinPack2D-v0", n_items=4))  # gym.make adds OrderEnforcing and PassiveEnvChecker
    with warnings.catch_warnings():
        warnings.simplefilter("error", BypassedWrapperWarning)
        as_simulator(env)
        R2Zero("SetPolicy", env, **TINY).learn(4)


@pytest.mark.parametrize(
    ("wrap", "names"),
    [
        (lambda e: TransformReward(e, lambda r: 2 * r), "TransformReward"),
        (lambda e: Monitor(RankedRewardWrapper(Monitor(e), max_reward=1.0)), "RankedRewardWrapper"),
        (lambda e: TransformReward(RankedRewardWrapper(Monitor(e)), lambda r: r), "TransformReward, RankedRewardWrapper"),
    ],
    ids=["transform-reward", "ranked-reward", "two"],
)
def test_bypassed_wrappers_warn_once(wrap, names):
    env = wrap(gym.make("sb3_r2:BinPack2D-v0", n_items=4))
    model = R2Zero("SetPolicy", env, **TINY)
    with pytest.warns(BypassedWrapperWarning, match=f"bypasses the wrapper\\(s\\) {names}:") as record:
        model.learn(4)
        model.learn(4)
    (message,) = [str(w.message) for w in record if issubclass(w.category, BypassedWrapperWarning)]
    assert ("R2Zero ranks the returns itself" in message) == ("RankedRewardWrapper" in names)


def test_solve_warns_about_a_bypassed_wrapper():
    model = R2Zero("SetPolicy", gym.make("sb3_r2:BinPack2D-v0", n_items=4), **TINY)
    env = TransformReward(gym.make("sb3_r2:BinPack2D-v0", n_items=4), lambda r: -r)
    env.reset(seed=0)
    with pytest.warns(BypassedWrapperWarning, match="TransformReward"):
        out = model.solve(env, n_simulations=2)
    assert out["reward"] > 0  # the unwrapped env's reward, as warned


def test_a_filter_that_drops_what_the_search_reads_warns():
    env = FilterObservation(gym.make("sb3_r2:BinPack2D-v0", n_items=4), ["item_features", "action_mask"])
    with pytest.warns(BypassedWrapperWarning, match="FilterObservation"):
        as_simulator(env)

"""``illegal_action="raise" | "penalty" | "remap"``, for mask-unaware tools: penalty ends the episode, remap plays legally."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.envs import BinPackEnv, check_packing, packing_reward


@pytest.mark.parametrize("bad", ["ignore", None, 1, "Penalty"])
def test_a_bad_value_fails_at_once_with_one_line(bad):
    with pytest.raises(ValueError, match="illegal_action must be one of 'raise', 'penalty', 'remap'") as e:
        BinPackEnv(dim=2, n_items=3, illegal_action=bad)
    assert "\n" not in str(e.value)


def test_raise_is_the_default():
    env = BinPackEnv(dim=2, n_items=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="masked out"):
        env.step(env.max_candidates - 1)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("illegal", ["masked", "out of range"])
def test_penalty_ends_the_episode_with_reward_zero(dim, illegal):
    env = BinPackEnv(dim=dim, n_items=4, illegal_action="penalty")
    env.reset(seed=1)
    env.step(0)
    before = env.get_state()
    n_legal = int(env.action_masks().sum())
    action = n_legal if illegal == "masked" else env.max_candidates + 3
    obs, reward, terminated, truncated, info = env.step(action)
    assert (reward, terminated, truncated) == (0.0, True, False)
    assert info["illegal_action"] is True and info["is_success"] is False
    assert env.get_state() is before and obs["action_mask"].sum() == n_legal  # nothing was placed
    with pytest.raises(ValueError, match="an illegal action ended it"):
        env.step(0)
    env.reset(seed=1)
    assert env.step(0)[4].get("illegal_action") is None  # a new episode plays normally


def test_penalty_still_refuses_an_action_that_is_not_an_index():
    env = BinPackEnv(dim=2, n_items=3, illegal_action="penalty")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="integer index"):
        env.step(0.5)


def test_a_mask_unaware_random_agent_plays_through_gym_make():
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=5, illegal_action="penalty")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    ends = {"illegal": 0, "packed": 0}
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            ends["illegal" if info.get("illegal_action") else "packed"] += 1
            assert reward == 0.0 if info.get("illegal_action") else reward > 0
            env.reset()
    assert ends["illegal"] > 0


@pytest.mark.parametrize("dim", [2, 3])
@settings(max_examples=25, deadline=None)
@given(actions=st.lists(st.integers(0, 10_000), min_size=5, max_size=5), seed=st.integers(0, 2**16))
def test_remap_plays_candidate_a_mod_n_and_packs_every_item(dim, actions, seed):
    env = BinPackEnv(dim=dim, n_items=5, illegal_action="remap")
    twin = BinPackEnv(dim=dim, n_items=5)  # the same moves, chosen legally
    env.reset(seed=seed)
    twin.reset(seed=seed)
    for t, a in enumerate(actions):
        n_legal = int(env.action_masks().sum())
        _, reward, terminated, truncated, info = env.step(a)
        _, twin_reward, *_ = twin.step(a % n_legal)
        assert info.get("illegal_action", False) is (a >= n_legal)
        assert info.get("played_action", a) == a % n_legal
        assert (reward, terminated, truncated) == (twin_reward, t == 4, False)
    positions, sizes = env.packing()
    assert check_packing(env.items, positions, sizes) == []
    assert reward == pytest.approx(packing_reward(env.items, positions, sizes))
    assert np.array_equal(positions, twin.packing()[0])


def test_remap_still_refuses_an_action_that_is_not_an_index():
    env = BinPackEnv(dim=2, n_items=3, illegal_action="remap")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="integer index"):
        env.step(0.5)


def test_plain_ppo_plays_full_length_episodes_with_remap():
    """Mask-unaware PPO: with "penalty" most of its episodes end at the first move; with "remap" every one packs all items."""
    from stable_baselines3 import PPO

    lengths = {}
    for mode in ("penalty", "remap"):
        env = gym.make("sb3_r2:BinPack2D-v0", n_items=4, illegal_action=mode)
        model = PPO("MultiInputPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(256)
        lengths[mode] = [ep["l"] for ep in model.ep_info_buffer]
        rewards = [ep["r"] for ep in model.ep_info_buffer]
        if mode == "remap":
            assert all(r > 0 for r in rewards)
    assert len(lengths["remap"]) == 256 // 4 and set(lengths["remap"]) == {4}
    assert np.mean(lengths["penalty"]) < 4

"""PackingEvalCallback is SB3's EvalCallback on a fixed test set: evaluations.npz, best_model.zip, StopTrainingOn*."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import (
    EvalCallback,
    StopTrainingOnNoModelImprovement,
    StopTrainingOnRewardThreshold,
)

from sb3_r2 import R2Zero
from sb3_r2.common.evaluation import PackingEvalCallback
from sb3_r2.envs import generate

TEST_SET = [generate(2, 4, 10, np.random.default_rng(s)) for s in range(3)]


def _ppo():
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=4)
    return MaskablePPO("MultiInputPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")


def _callback(**kwargs):
    return PackingEvalCallback(gym.make("sb3_r2:BinPack2D-v0", n_items=4), TEST_SET, **kwargs)


def test_it_writes_evaluations_npz_and_the_best_model_as_eval_callback_does(tmp_path):
    model = _ppo()
    callback = _callback(log_path=str(tmp_path / "logs"), best_model_save_path=str(tmp_path / "best"))
    assert isinstance(callback, EvalCallback)
    model.learn(48, callback=callback)
    data = np.load(tmp_path / "logs" / "evaluations.npz")
    assert data["timesteps"].tolist() == [16, 32, 48]
    assert data["results"].shape == (3, len(TEST_SET)) and (data["ep_lengths"] == 4).all()
    assert data["results"].mean(axis=1).tolist() == pytest.approx([m for _, m, _ in callback.evaluations])
    assert callback.best_mean_reward == pytest.approx(data["results"].mean(axis=1).max())
    assert callback.last_mean_reward == pytest.approx(data["results"][-1].mean())
    best = MaskablePPO.load(tmp_path / "best" / "best_model.zip")
    assert best.observation_space == model.observation_space
    assert [p.name for p in (tmp_path / "logs").iterdir()] == ["evaluations.npz"]  # no temporary left behind


def test_stop_training_on_reward_threshold_stops_after_the_first_evaluation():
    model = _ppo()
    callback = _callback(callback_on_new_best=StopTrainingOnRewardThreshold(reward_threshold=0.0))
    model.learn(160, callback=callback)
    assert [t for t, _, _ in callback.evaluations] == [16] and model.num_timesteps == 17  # one move after it


def test_stop_training_on_no_model_improvement_reads_the_evaluations():
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=4)
    kwargs = dict(n_simulations=4, episodes_per_iteration=4, n_parallel_games=4, gradient_steps=2, batch_size=8)
    model = R2Zero("SetPolicy", env, **kwargs, policy_kwargs=dict(embed_dim=16, n_layers=1, head_dim=16), seed=0)
    stop = StopTrainingOnNoModelImprovement(max_no_improvement_evals=0, min_evals=1)
    callback = _callback(callback_after_eval=stop)
    model.learn(400, callback=callback)
    rewards = [m for _, m, _ in callback.evaluations]
    # it stops at the first evaluation that is no better than the best before it, or runs to the end
    stopped = next((k for k in range(1, len(rewards)) if rewards[k] <= max(rewards[:k])), None)
    if stopped is None:
        assert model.num_timesteps >= 400
    else:
        assert len(rewards) == stopped + 1 and model.num_timesteps < 400

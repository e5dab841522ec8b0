"""R2Zero's self-play games reach a ``Monitor(env, path)`` file, one row per game (sb3_r2/common/monitor_rows.py),
so that SB3's ``load_results``/``results_plotter`` and rl-zoo3's ``plot_train`` draw them."""

from __future__ import annotations

import sys

import gymnasium as gym
import matplotlib
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.monitor import Monitor, load_results
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_r2 import R2Zero
from sb3_r2.common.monitor_rows import env_monitors, record_episode

matplotlib.use("Agg")
from matplotlib import pyplot as plt  # noqa: E402  (after the backend is chosen)

th.set_num_threads(1)

TINY = {
    "n_simulations": 2,
    "episodes_per_iteration": 4,
    "n_parallel_games": 4,
    "gradient_steps": 1,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
}


def _train(monitor: Monitor, timesteps: int = 40) -> R2Zero:
    model = R2Zero("SetPolicy", monitor, seed=0, device="cpu", **TINY)
    model.learn(timesteps)
    return model


@pytest.mark.parametrize("info_keywords", [(), ("is_success", "ranked_reward")])
def test_every_self_play_game_is_one_row_of_the_monitor_file(tmp_path, info_keywords):
    monitor = Monitor(gym.make("sb3_r2:BinPack2D-v0", n_items=4), str(tmp_path / "run"), info_keywords=info_keywords)
    model = _train(monitor)
    monitor.close()
    rows = load_results(str(tmp_path))
    assert len(rows) == model._episode_num > 0
    assert int(rows["l"].sum()) == model.num_timesteps
    # the raw returns (C*/C in (0, 1]), not the ranked +-1, and the same games as rollout/ep_rew_mean's
    assert np.allclose(rows["r"], [ep["r"] for ep in model.ep_info_buffer], atol=1e-6)
    assert ((rows["r"] > 0) & (rows["r"] <= 1)).all()
    assert (np.diff(rows["t"]) >= 0).all()
    assert monitor.get_episode_rewards() == [ep["r"] for ep in model.ep_info_buffer]
    assert monitor.get_total_steps() == model.num_timesteps
    for key in info_keywords:
        assert rows[key].notna().all(), key
    if "ranked_reward" in info_keywords:
        assert set(rows["ranked_reward"]) <= {-1.0, 1.0}


def test_a_monitor_inside_other_wrappers_and_a_vec_env_gets_the_rows(tmp_path):
    inner = Monitor(gym.make("sb3_r2:BinPack2D-v0", n_items=4), str(tmp_path / "inner"))
    model = _train(DummyVecEnv([lambda: gym.wrappers.TimeLimit(inner, 100)]), 16)
    assert env_monitors(model.env) == [inner]
    assert len(load_results(str(tmp_path))) == model._episode_num


def test_sb3_and_zoo_plots_draw_the_games(tmp_path, monkeypatch):
    folder = tmp_path / "logs" / "r2zero" / "BinPack2D-v0_1"  # the zoo's layout
    folder.mkdir(parents=True)
    monitor = Monitor(gym.make("sb3_r2:BinPack2D-v0", n_items=4), str(folder / "0"))
    model = _train(monitor)
    monitor.close()
    from stable_baselines3.common import results_plotter

    plt.close("all")
    results_plotter.plot_results([str(folder)], None, results_plotter.X_TIMESTEPS, "r2zero")
    points = plt.gcf().axes[0].collections[0].get_offsets()  # the scatter of every episode
    assert len(points) == model._episode_num and points[-1][0] == model.num_timesteps
    plt.close("all")

    pytest.importorskip("seaborn")  # the zoo extra brings it
    from rl_zoo3.plots.plot_train import plot_train

    argv = ["plot_train", "-a", "r2zero", "-e", "BinPack2D-v0", "-f", str(tmp_path / "logs"), "-w", "2"]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(plt, "show", lambda: None)
    plot_train()
    lines = plt.gcf().axes[0].get_lines()
    assert len(lines) == 1 and len(lines[0].get_xdata()) == model._episode_num - 1  # a rolling mean over 2 games
    plt.close("all")


def test_record_episode_writes_what_monitor_step_writes(tmp_path):
    stepped = Monitor(gym.make("sb3_r2:BinPack2D-v0", n_items=3), str(tmp_path / "a"), info_keywords=("is_success",))
    obs, _ = stepped.reset(seed=0)
    ret, length, done, info = 0.0, 0, False, {}
    while not done:
        obs, r, term, trunc, info = stepped.step(int(np.flatnonzero(obs["action_mask"])[0]))
        ret, length, done = ret + float(r), length + 1, term or trunc
    recorded = Monitor(gym.make("sb3_r2:BinPack2D-v0", n_items=3), str(tmp_path / "b"), info_keywords=("is_success",))
    row = record_episode(recorded, ret, length, info)
    assert {k: v for k, v in row.items() if k != "t"} == {k: v for k, v in info["episode"].items() if k != "t"}
    assert recorded.get_episode_rewards() == stepped.get_episode_rewards()
    assert recorded.get_episode_lengths() == stepped.get_episode_lengths() and recorded.get_total_steps() == length
    stepped.close()
    recorded.close()
    rows = load_results(str(tmp_path))  # both files: the same row but for the time
    assert len(rows) == 2 and all(rows[k].nunique() == 1 for k in ("r", "l", "is_success"))

"""R2Zero (sb3_r2/r2zero): learning, SB3 integration (callbacks, logger, save/load), determinism, CLI."""

from __future__ import annotations

import csv
import os

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.logger import configure

from sb3_r2 import R2Zero
from sb3_r2.envs.geometry import check_packing
from sb3_r2.r2zero.r2zero import GameReplay

th.set_num_threads(1)

TINY = {
    "n_simulations": 4,
    "episodes_per_iteration": 4,
    "n_parallel_games": 4,
    "gradient_steps": 2,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
}


def tiny(n_items: int = 4, **kwargs) -> R2Zero:
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=n_items)
    return R2Zero("SetPolicy", env, **{"seed": 0, "device": "cpu", **TINY, **kwargs})


def greedy_rewards(model: R2Zero, n_items: int, seeds) -> np.ndarray:
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=n_items)
    out = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        done, r = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, done, _, _ = env.step(int(action))
        out.append(r)
    return np.array(out)


@pytest.mark.parametrize(
    "search",
    [
        {"n_simulations": 16},
        # Gumbel AlphaZero (Danihelka et al. 2022) at half the simulations
        {"search": "gumbel", "max_considered_actions": 4, "n_simulations": 8},
    ],
    ids=["puct", "gumbel"],
)
def test_learning_improves_on_tiny_problem(search):
    seeds = range(1000, 1040)
    model = tiny(
        5,
        **search,
        episodes_per_iteration=16,
        n_parallel_games=16,
        gradient_steps=20,
        batch_size=32,
        policy_kwargs={"embed_dim": 32, "head_dim": 32},
    )
    before = greedy_rewards(model, 5, seeds).mean()
    model.learn(16 * 5 * 12)
    after = greedy_rewards(model, 5, seeds).mean()
    assert after > before + 0.02, (before, after)


class Recorder(BaseCallback):
    def __init__(self):
        super().__init__()
        self.steps = self.starts = self.ends = self.done_count = 0
        self.training_end = False

    def _on_step(self) -> bool:
        assert self.locals["dones"].shape == (1,) and len(self.locals["infos"]) == 1
        self.steps += 1
        if self.locals["dones"][0]:
            self.done_count += 1
            assert "episode" in self.locals["infos"][0] and "ranked_reward" in self.locals["infos"][0]
        return True

    def _on_rollout_start(self) -> None:
        self.starts += 1

    def _on_rollout_end(self) -> None:
        self.ends += 1

    def _on_training_end(self) -> None:
        self.training_end = True


def test_callbacks_and_logger_keys(tmp_path):
    model = tiny()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    rec = Recorder()
    ckpt = CheckpointCallback(16, str(tmp_path / "ckpt"), name_prefix="m")
    model.learn(48, callback=[rec, ckpt], progress_bar=True)
    assert rec.steps == model.num_timesteps == 48
    assert rec.starts == rec.ends == 3 and rec.done_count == 12 and rec.training_end
    assert len(list((tmp_path / "ckpt").glob("m_*.zip"))) == 3
    with open(tmp_path / "progress.csv") as f:
        header = next(csv.reader(f))
    for key in (
        "rollout/ep_rew_mean",
        "rollout/ep_len_mean",
        "rollout/success_rate",
        "train/replay_moves",
        "r2/threshold",
        "r2/win_rate",
        "train/policy_loss",
        "train/value_loss",
        "train/entropy",
        "train/learning_rate",
        "time/fps",
        "time/simulations_per_second",
    ):
        assert key in header, key


def test_eval_callback_stops_training(tmp_path):
    model = tiny()
    stop = StopTrainingOnRewardThreshold(reward_threshold=0.0)
    eval_env = gym.make("sb3_r2:BinPack2D-v0", n_items=4)
    cb = EvalCallback(eval_env, callback_on_new_best=stop, eval_freq=8, n_eval_episodes=2, log_path=str(tmp_path))
    model.learn(1000, callback=cb)
    assert model.num_timesteps == 8  # stopped by the first evaluation, mid-iteration


def test_save_load_round_trip(tmp_path):
    model = tiny()
    model.learn(32)
    obs = [gym.make("sb3_r2:BinPack2D-v0", n_items=4).reset(seed=s)[0] for s in range(5)]
    model.save(tmp_path / "m.zip")
    model.save_replay_buffer(tmp_path / "d.npz")
    loaded = R2Zero.load(tmp_path / "m.zip", env=gym.make("sb3_r2:BinPack2D-v0", n_items=4), device="cpu")
    for o in obs:
        assert model.predict(o)[0] == loaded.predict(o)[0]
        l1, v1 = model.policy.net(th.as_tensor(o["actions"][None]), th.as_tensor(o["action_mask"][None]))
        l2, v2 = loaded.policy.net(th.as_tensor(o["actions"][None]), th.as_tensor(o["action_mask"][None]))
        th.testing.assert_close(l1, l2)
        th.testing.assert_close(v1, v2)
    np.testing.assert_array_equal(loaded.reward_buffer.values, model.reward_buffer.values)
    assert loaded.reward_buffer.threshold() == model.reward_buffer.threshold()
    assert loaded.reward_buffer.get_state()["rng_state"] == model.reward_buffer.get_state()["rng_state"]
    s1 = model.policy.optimizer.state_dict()["state"]
    s2 = loaded.policy.optimizer.state_dict()["state"]
    assert s1.keys() == s2.keys() and all(th.equal(s1[k]["exp_avg"], s2[k]["exp_avg"]) for k in s1)
    assert loaded.n_simulations == 4 and loaded.percentile == 75.0
    assert len(loaded.replay_buffer) == 0
    loaded.load_replay_buffer(tmp_path / "d.npz")
    assert len(loaded.replay_buffer) == len(model.replay_buffer) == 32
    loaded.learn(16, reset_num_timesteps=False)
    assert loaded.num_timesteps == 48
    # without an env: prediction and MCTS inference still work
    bare = R2Zero.load(tmp_path / "m.zip", device="cpu")
    assert bare.predict(obs[0])[0] == model.predict(obs[0])[0]
    with pytest.raises(RuntimeError, match="needs an env"):
        bare.learn(10)


def _seeded(env_id: str, env_kwargs: dict, seed: int = 0, **kwargs) -> R2Zero:
    model = R2Zero("SetPolicy", gym.make(env_id, **env_kwargs), **{"seed": seed, "device": "cpu", **TINY, **kwargs})
    model.learn(48)
    return model


@pytest.mark.parametrize(
    ("env_id", "env_kwargs", "kwargs"),
    [
        ("sb3_r2:BinPack2D-v0", {"n_items": 4}, {"n_simulations": 6}),
        ("sb3_r2:BinPack3D-v0", {"n_items": 4, "side": 10}, {"mirror_augment": True, "reanalyse_fraction": 0.5}),
        ("sb3_r2:TSP-v0", {"n_cities": 5}, {"search": "gumbel"}),
    ],
)
def test_determinism_same_seed(env_id, env_kwargs, kwargs):
    """Same seed, same parameters, ranked-reward buffer and replay (benchmarks/training_fingerprint.py pins the same
    across code changes)."""
    runs = [_seeded(env_id, env_kwargs, **kwargs) for _ in range(2)]
    for p1, p2 in zip(runs[0].policy.parameters(), runs[1].policy.parameters()):
        assert th.equal(p1, p2)
    np.testing.assert_array_equal(runs[0].reward_buffer.values, runs[1].reward_buffer.values)
    for a, b in zip(runs[0].replay_buffer.flat(), runs[1].replay_buffer.flat()):
        assert all(np.array_equal(x, y) for x, y in zip(a, b))
    other = _seeded(env_id, env_kwargs, seed=1, **kwargs)
    assert not np.array_equal(other.reward_buffer.values, runs[0].reward_buffer.values)


class Interrupt(BaseCallback):
    def __init__(self, at: int):
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            raise KeyboardInterrupt
        return True


def test_keyboard_interrupt_leaves_usable_model(tmp_path):
    model = tiny()
    with pytest.raises(KeyboardInterrupt):
        model.learn(1000, callback=Interrupt(22))
    assert model.num_timesteps == 22
    obs, _ = gym.make("sb3_r2:BinPack2D-v0", n_items=4).reset(seed=0)
    assert obs["action_mask"][int(model.predict(obs)[0])]
    model.save(tmp_path / "m.zip")
    model.learn(16)
    assert model.num_timesteps == 16


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"percentile": 100}, "percentile"),
        ({"percentile": 0}, "percentile"),
        ({"n_simulations": 0}, "n_simulations"),
        ({"episodes_per_iteration": 2.5}, "episodes_per_iteration"),
        ({"batch_size": 0}, "batch_size"),
        ({"c_puct": -1}, "c_puct"),
        ({"dirichlet_fraction": 1.5}, "dirichlet_fraction"),
        ({"temperature": -1.0}, "temperature"),
        ({"replay_games": 0}, "replay_games"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        tiny(**kwargs)


def test_bad_env_is_rejected():
    with pytest.raises(ValueError, match="'actions'"):
        R2Zero("SetPolicy", gym.make("CartPole-v1"))


@pytest.mark.parametrize("percentile", [None, 50.0])
def test_rank_free_and_other_percentiles(percentile):
    model = tiny(percentile=percentile)
    model.learn(16)
    z = [g[3] for g in model.replay_buffer.games]
    if percentile is None:
        assert all(0 < v <= 1 for v in z) and np.isnan(model.reward_buffer.threshold())
    else:
        assert set(z) <= {-1.0, 1.0}


def test_terminal_value_follows_current_threshold():
    model = tiny()
    r = np.array([0.5, 0.7, 0.9, 1.0])
    np.testing.assert_array_equal(model._terminal_value(r), 0.0)  # empty buffer
    model.reward_buffer.add(0.7)
    np.testing.assert_array_equal(model._terminal_value(r), [-1, 0, 1, 1])
    for _ in range(5):
        model.reward_buffer.add(0.95)
    np.testing.assert_array_equal(model._terminal_value(r), [-1, -1, -1, 1])


def test_solve_items_and_env():
    model = tiny(5)
    items = [np.array([[2, 3], [3, 1], [1, 1], [4, 2], [2, 2]]), np.array([[5, 1], [1, 4], [2, 2]])]
    res = model.solve(items, n_simulations=8)
    for it, r in zip(items, res):
        assert not check_packing(it, r["positions"], r["sizes"])
        assert 0 < r["reward"] <= 1 and len(r["actions"]) == len(it)
    one = model.solve(items[0], n_simulations=8)
    assert one["reward"] == res[0]["reward"]
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=5)
    env.reset(seed=3)
    out = model.solve(env, n_simulations=8)
    assert out["info"]["reward"] == pytest.approx(out["reward"])
    with pytest.raises(ValueError, match="2D"):
        model.solve(np.ones((3, 3), int))


def test_replay_collate_pads():
    samples = [
        (np.ones((2, 3), np.float32), np.ones(2, bool), np.array([0.5, 0.5]), 1.0),
        (np.ones((4, 3), np.float32), np.ones(4, bool), np.full(4, 0.25), -1.0),
    ]
    a, m, p, z = GameReplay.collate(samples)
    assert a.shape == (2, 4, 3) and m.sum() == 6 and p[0, 2:].sum() == 0 and z.tolist() == [1.0, -1.0]


def test_cli_train_and_solve(tmp_path, capsys):
    from sb3_r2.experiments.cli import main

    model_path = str(tmp_path / "m.zip")
    rc = main(
        [
            "train",
            "--env",
            "BinPack2D-v0",
            "--n-items",
            "4",
            "--simulations",
            "4",
            "--episodes-per-iteration",
            "4",
            "--n-parallel-games",
            "4",
            "--gradient-steps",
            "2",
            "--total-timesteps",
            "16",
            "--percentile",
            "none",
            "--embed-dim",
            "8",
            "--head-dim",
            "8",
            "--save",
            model_path,
            "--verbose",
            "0",
        ]
    )
    assert rc == 0 and os.path.isfile(model_path)
    assert R2Zero.load(model_path).percentile is None
    inst = str(tmp_path / "i.json")
    assert main(["generate", "--dim", "2", "--n-items", "4", "--count", "2", "--seed", "5", "--out", inst]) == 0
    for method in ("r2", "r2-net", "mcts"):
        out = str(tmp_path / f"{method}.json")
        rc = main(
            [
                "solve",
                "--method",
                method,
                "--model",
                model_path,
                "--simulations",
                "8",
                "--instances",
                inst,
                "--out",
                out,
                "--quiet",
            ]
        )
        assert rc == 0 and os.path.isfile(out), method
    rc = main(["solve", "--method", "r2", "--model", str(tmp_path / "missing.zip"), "--instances", inst, "--out", out])
    assert rc == 2 and "not found" in capsys.readouterr().err


def test_wandb_disabled(tmp_path, monkeypatch):
    wandb = pytest.importorskip("wandb")
    from wandb.integration.sb3 import WandbCallback

    monkeypatch.setenv("WANDB_MODE", "disabled")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    run = wandb.init(project="sb3-r2-test", sync_tensorboard=True, dir=str(tmp_path))
    model = tiny(tensorboard_log=str(tmp_path / "tb"))
    model.learn(16, callback=WandbCallback(verbose=0))
    run.finish()
    assert model.num_timesteps == 16


def test_load_accepts_env_differing_only_in_unread_keys(tmp_path):
    from gymnasium.wrappers import FilterObservation

    model = tiny()
    model.save(tmp_path / "m.zip")
    env = FilterObservation(gym.make("sb3_r2:BinPack2D-v0", n_items=4), ["actions", "action_mask"])
    loaded = R2Zero.load(tmp_path / "m.zip", env=env, device="cpu")
    obs, _ = env.reset(seed=0)
    assert loaded.predict(obs)[0] == model.predict(obs)[0]
    loaded.learn(16)
    with pytest.raises(ValueError):
        R2Zero.load(tmp_path / "m.zip", env=gym.make("sb3_r2:BinPack2D-v0", n_items=5))


def test_solve_is_not_capped_by_a_small_models_action_space():
    """A model trained with a small K searches the full default candidate set of a larger instance."""
    from sb3_r2.envs import check_packing, generate

    model = R2Zero("SetPolicy", gym.make("BinPack3D-v0", n_items=3, max_candidates=8), seed=0, device="cpu")
    items = generate(3, 12, 10, 0)
    res = model.solve(items, n_simulations=8)
    assert check_packing(items, res["positions"], res["sizes"]) == []
    assert max(res["actions"]) >= 8  # an action the model's own K could not express


def test_r2_net_is_not_capped_by_a_small_models_action_space(tmp_path, monkeypatch):
    """``r2-net`` plays the network over the env's default candidates, not the model's K."""
    from sb3_r2.baselines import SolveOptions
    from sb3_r2.baselines.search_methods import solve_r2_net
    from sb3_r2.envs import check_packing, generate
    from sb3_r2.envs.binpack import BinPackEnv

    model = R2Zero("SetPolicy", gym.make("BinPack3D-v0", n_items=3, max_candidates=8), seed=0, device="cpu")
    path = tmp_path / "k8.zip"
    model.save(path)
    items = generate(3, 12, 10, 0)
    chosen: list[int] = []
    step = BinPackEnv.step

    def spy(self, action):
        chosen.append(int(action))
        return step(self, action)

    monkeypatch.setattr(BinPackEnv, "step", spy)
    res = solve_r2_net(items, 3, SolveOptions(model=str(path)))
    assert check_packing(items, res.positions, res.sizes) == []
    assert max(chosen) >= 8  # an action the model's own K could not express

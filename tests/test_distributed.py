"""Distributed self-play on Ray (issue #15): learning with workers, the one ranked-reward buffer, the same results
with 1 or 2 workers, a killed worker's games replayed, Ctrl-C, checkpoints, settings and files."""

from __future__ import annotations

import csv
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import configure

from sb3_r2 import R2Zero
from sb3_r2.common.ranked_reward import RankedRewardBuffer

ray = pytest.importorskip("ray")

th.set_num_threads(1)

TINY = {
    "n_simulations": 4,
    "episodes_per_iteration": 8,
    "n_parallel_games": 3,  # chunks of 3, 3 and 2 games: more chunks than workers, one of them short
    "gradient_steps": 2,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
}
ITERATION = 8 * 4  # moves of one iteration on 4 items


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    if started:
        ray.shutdown()


def tiny(n_workers: int = 2, n_items: int = 4, **kwargs) -> R2Zero:
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=n_items)
    return R2Zero("SetPolicy", env, **{"seed": 0, "device": "cpu", "n_workers": n_workers, **TINY, **kwargs})


class Games(BaseCallback):
    """Records every finished game's info, the moves and the workers that played them; optionally acts at a step."""

    def __init__(self, act_at: int | None = None, act=None):
        super().__init__()
        self.infos: list[dict] = []
        self.steps = 0
        self.act_at, self.act = act_at, act
        self.collector = None

    def _on_step(self) -> bool:
        assert self.locals["dones"].shape == (1,) and len(self.locals["infos"]) == 1
        self.steps += 1
        self.collector = self.model._collector
        if self.locals["dones"][0]:
            self.infos.append(self.locals["infos"][0])
        if self.act_at is not None and self.num_timesteps == self.act_at:
            self.act(self.model)
        return True


def params(model: R2Zero) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.parameters()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[R2Zero, Games, object]:
    """Three iterations with two workers, recorded, with SB3's CheckpointCallback every 16 moves."""
    model = tiny(2)
    rec = Games()
    folder = tmp_path_factory.mktemp("ckpt")
    model.learn(3 * ITERATION, callback=[rec, CheckpointCallback(16, str(folder), name_prefix="m")])
    return model, rec, folder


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


def test_two_workers_learn_and_log(tmp_path):
    seeds = range(1000, 1030)
    model = tiny(
        2,
        6,
        n_simulations=16,
        episodes_per_iteration=16,
        n_parallel_games=8,
        gradient_steps=20,
        batch_size=32,
        policy_kwargs={"embed_dim": 32, "head_dim": 32},
    )
    model.set_logger(configure(str(tmp_path), ["csv"]))
    before = greedy_rewards(model, 6, seeds).mean()
    model.learn(16 * 6 * 8)
    after = greedy_rewards(model, 6, seeds).mean()
    assert after > before + 0.02, (before, after)
    with open(tmp_path / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    for key in ("time/games_per_second", "time/worker_utilisation", "time/learner_idle", "r2/threshold"):
        assert key in rows[-1] and float(rows[-1][key]) >= 0, key
    assert 0 < float(rows[-1]["time/worker_utilisation"]) <= 1


def test_one_buffer_ranks_all_workers_games_in_game_order(reference):
    model, rec, _ = reference
    assert rec.steps == model.num_timesteps == 3 * ITERATION and len(rec.infos) == 24
    # every chunk of every iteration was ingested in order, and both workers played some of each iteration
    assert [it for it, _ in rec.collector.played_by] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    for it in range(3):
        assert len({pid for i, pid in rec.collector.played_by if i == it}) == 2
    # each game was ranked against the threshold of ALL games before it (both workers'), as one buffer does
    replay = RankedRewardBuffer(model.reward_buffer_size, model.percentile, model.max_reward, seed=[0, 0x5232])
    for info in rec.infos:
        z, thr = replay.add_and_rank(info["episode"]["r"])
        assert (z, thr) == (info["ranked_reward"], info["rank_threshold"])
    values = [np.asarray(b.get_state()["values"]) for b in (replay, model.reward_buffer)]
    np.testing.assert_array_equal(*values)
    assert len(model.replay_buffer.flat()) == 3 * ITERATION


def test_same_results_with_one_or_two_workers(reference):
    model, rec, _ = reference
    one = tiny(1)
    rec1 = Games()
    one.learn(3 * ITERATION, callback=rec1)
    assert [(i["ranked_reward"], i["rank_threshold"], i["episode"]["r"]) for i in rec1.infos] == [
        (i["ranked_reward"], i["rank_threshold"], i["episode"]["r"]) for i in rec.infos
    ]
    for a, b in zip(params(one), params(model)):
        assert th.equal(a, b)  # bit for bit: a chunk's lockstep batches do not depend on the worker count


def test_killed_worker_games_are_replayed(reference):
    model, rec, _ = reference
    killed = []

    def kill(m: R2Zero) -> None:  # while the learner ingests the first chunk, the other worker is still busy
        killed.append(m._collector.workers[1])
        ray.kill(m._collector.workers[1], no_restart=True)

    faulty = tiny(2)
    rec2 = Games(act_at=ITERATION + 1, act=kill)
    faulty.learn(3 * ITERATION, callback=rec2)
    assert killed and rec2.collector.restarts >= 1 and rec2.collector.replayed >= 1
    # no game lost or counted twice, and the replayed games are the games the dead worker would have played
    assert rec2.steps == faulty.num_timesteps == 3 * ITERATION
    assert [i["episode"]["r"] for i in rec2.infos] == [i["episode"]["r"] for i in rec.infos]
    for a, b in zip(params(faulty), params(model)):
        assert th.equal(a, b)


def test_async_selfplay_bounds_the_policy_lag(tmp_path):
    model = tiny(2, async_selfplay=True, max_policy_lag=1)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    rec = Games()
    model.learn(3 * ITERATION, callback=rec)
    assert rec.steps == 3 * ITERATION and len(rec.infos) == 24
    with open(tmp_path / "progress.csv") as f:
        lags = [float(r["time/policy_lag"]) for r in csv.DictReader(f)]
    assert lags[0] == 0 and all(0 <= lag <= 1 for lag in lags), lags


class Interrupt(BaseCallback):
    def __init__(self, at: int):
        super().__init__()
        self.at = at
        self.workers = []

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            self.workers = list(self.model._collector.workers)
            raise KeyboardInterrupt
        return True


def test_keyboard_interrupt_shuts_workers_down_and_model_trains_without_ray(tmp_path, monkeypatch):
    model = tiny(2)
    stop = Interrupt(ITERATION + 5)
    with pytest.raises(KeyboardInterrupt):
        model.learn(10 * ITERATION, callback=stop)
    assert model.num_timesteps == ITERATION + 5 and model._collector is None
    for worker in stop.workers:
        with pytest.raises(ray.exceptions.RayActorError):
            ray.get(worker.pid.remote(), timeout=60)
    model.save(tmp_path / "m.zip")
    # the saved worker setting comes back; without Ray the model loads, solves and trains in-process
    monkeypatch.setitem(sys.modules, "ray", None)
    loaded = R2Zero.load(tmp_path / "m.zip", env=gym.make("sb3_r2:BinPack2D-v0", n_items=4), device="cpu")
    assert loaded.n_workers == 2
    with pytest.raises(ImportError, match=r"pip install 'sb3-r2\[ray\]'"):
        loaded.learn(ITERATION)
    again = R2Zero.load(tmp_path / "m.zip", env=gym.make("sb3_r2:BinPack2D-v0", n_items=4), device="cpu", n_workers=0)
    again.learn(ITERATION)
    assert again.num_timesteps == ITERATION


def test_checkpoint_callback_during_distributed_training(reference):
    model, _, folder = reference
    files = {int(f.stem.split("_")[1]): f for f in folder.glob("m_*_steps.zip")}
    assert sorted(files) == list(range(16, 3 * ITERATION + 1, 16))
    loaded = R2Zero.load(files[3 * ITERATION], env=gym.make("sb3_r2:BinPack2D-v0", n_items=4), device="cpu")
    assert loaded.n_workers == 2 and loaded.num_timesteps == 3 * ITERATION  # saved at the last move, before training
    obs, _ = gym.make("sb3_r2:BinPack2D-v0", n_items=4).reset(seed=0)
    assert obs["action_mask"][int(loaded.predict(obs)[0])]


def test_old_model_files_load_without_worker_settings(tmp_path):
    model = tiny(0)
    # as a file written before these settings existed
    model.save(tmp_path / "old.zip", exclude=["n_workers", "ray_address", "async_selfplay", "max_policy_lag"])
    loaded = R2Zero.load(tmp_path / "old.zip", device="cpu")
    assert (loaded.n_workers, loaded.ray_address, loaded.async_selfplay, loaded.max_policy_lag) == (0, None, False, 1)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"n_workers": -1}, "n_workers"),
        ({"n_workers": 1.5}, "n_workers"),
        ({"ray_address": ""}, "ray_address"),
        ({"async_selfplay": 1}, "async_selfplay"),
        ({"max_policy_lag": 0}, "max_policy_lag"),
    ],
)
def test_bad_worker_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        tiny(**{"n_workers": 0, **kwargs})


def test_train_flags():
    import argparse

    from sb3_r2.experiments.train import add_arguments, config_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    base = ["--total-timesteps", "8", "--save", "m.zip"]
    args = p.parse_args([*base, "--workers", "3", "--ray-address", "auto", "--async-selfplay", "--max-policy-lag", "2"])
    names = ("n_workers", "ray_address", "async_selfplay", "max_policy_lag")
    assert [config_from_args(args)[k] for k in names] == [3, "auto", True, 2]
    assert [config_from_args(p.parse_args(base))[k] for k in names] == [0, None, False, 1]


def test_train_without_ray_is_one_line(tmp_path, monkeypatch, capsys):
    from sb3_r2.experiments.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)
    argv = ["train", "--n-items", "4", "--total-timesteps", "8", "--workers", "2", "--save", str(tmp_path / "m.zip")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'sb3-r2[ray]'" in err[0] and err[0].startswith("sb3-r2 train: error:"), err
    assert not (tmp_path / "m.zip").exists()


def test_more_workers_than_cpus_is_refused():
    with pytest.raises(ValueError, match="n_workers=3 needs 3 CPUs, this Ray has 2"):
        tiny(3).learn(ITERATION)


@pytest.mark.parametrize("address", [None, "auto", "ray://head:10001"])
def test_init_ray_joins_or_starts(monkeypatch, address):
    from sb3_r2.common.distributed import init_ray

    calls = []
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda **kw: calls.append(kw))
    init_ray(address, 3)
    if address is None:  # a local Ray with a CPU for every worker at least
        assert calls[0]["num_cpus"] >= 3 and "address" not in calls[0] and calls[0]["include_dashboard"] is False
    else:
        assert calls[0]["address"] == address and "num_cpus" not in calls[0]
    monkeypatch.setattr(ray, "is_initialized", lambda: True)
    init_ray(address, 3)
    assert len(calls) == 1  # an initialised Ray is used as it is

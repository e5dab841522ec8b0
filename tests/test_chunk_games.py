"""The worker chunk size (``chunk_games``): chunks cut by it and not by the worker count, so that 1 and 2 workers give
the same games and parameters, and the default keeps two workers busy."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_r2 import R2Zero

ray = pytest.importorskip("ray")

th.set_num_threads(1)


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    if started:
        ray.shutdown()


def learn(n_workers: int, **kwargs) -> R2Zero:
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=4)
    settings = {
        "n_simulations": 4,
        "episodes_per_iteration": 6,
        "n_parallel_games": 50,  # more than the chunk: chunk_games alone cuts the iteration
        "chunk_games": 2,
        "gradient_steps": 2,
        "batch_size": 8,
        "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
        "seed": 0,
        "device": "cpu",
        "n_workers": n_workers,
    }
    model = R2Zero("SetPolicy", env, **{**settings, **kwargs})
    seen = Collector()
    model.learn(2 * 6 * 4, callback=seen)
    model.played_by = seen.played_by
    return model


class Collector(BaseCallback):
    """The (iteration, worker pid) of every chunk ingested, read from the collector before learn() ends it."""

    def _on_step(self) -> bool:
        self.played_by = list(self.model._collector.played_by)
        return True


def test_chunks_of_chunk_games_give_the_same_results_with_one_or_two_workers():
    one, two = learn(1), learn(2)
    # three chunks of 2 per iteration, and both workers played in each iteration
    assert [it for it, _ in two.played_by] == [0, 0, 0, 1, 1, 1]
    assert all(len({pid for i, pid in two.played_by if i == it}) == 2 for it in (0, 1))
    assert one.reward_buffer.values.tolist() == two.reward_buffer.values.tolist()
    for a, b in zip(one.policy.parameters(), two.policy.parameters()):
        assert th.equal(a, b)


def test_chunk_size_is_chunk_games_capped_by_the_lockstep_batch():
    from sb3_r2.r2zero.distributed_selfplay import chunk_size

    env = gym.make("sb3_r2:BinPack2D-v0", n_items=4)
    # the default: the 50 games of an iteration in two chunks of 25
    for kwargs, size in [({}, 25), ({"chunk_games": 7}, 7), ({"n_parallel_games": 5}, 5), ({"episodes_per_iteration": 3}, 3)]:
        model = R2Zero("SetPolicy", env, n_workers=1, device="cpu", seed=0, **kwargs)
        assert chunk_size(model.chunk_games, model.n_parallel_games, model.episodes_per_iteration) == size

"""Ranked rewards on a task other than packing: plain SB3 PPO on a small number-partitioning game.

**The game.** Ten positive integers, offered one at a time in a random order; at step ``t`` the agent puts
number ``t`` on the left (0) or the right (1) side. After the 10th decision the episode ends with score
``(1 + min(L, R)) / (1 + max(L, R))`` in ``(0, 1]`` for the side sums ``L`` and ``R``; ``1`` exactly for a
perfect split. Every earlier reward is ``0``, as in bin packing. Instances are built with a perfect split
(five numbers in ``[10, 99]`` on one side, a random split of their sum into five on the other), so, as in
the paper's packing instances, the optimum is known to be ``1``.

Settings: the raw score, and :class:`sb3_r2.RankedRewardWrapper` (alpha = 75, buffer 250,
``max_reward=1.0``) around ``Monitor`` (so ``rollout/ep_rew_mean`` is the raw score). One env per agent,
hence one buffer, as in the paper. Each trained model plays a fixed test set deterministically.

    python examples/ranked_ppo_other_task.py --timesteps 30000 --seeds 0 1 2 --n-test 200
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor

from sb3_r2 import RankedRewardWrapper

N_ITEMS = 10
TEST_SEED = 20240612


def generate_numbers(rng: np.random.Generator, n_items: int = N_ITEMS) -> np.ndarray:
    """``n_items`` (even) positive integers that split into two halves of equal sum, shuffled."""
    half = n_items // 2
    left = rng.integers(10, 100, size=half)
    total = int(left.sum())
    cuts = np.sort(rng.choice(np.arange(1, total), size=half - 1, replace=False))
    right = np.diff(np.concatenate([[0], cuts, [total]]))
    return rng.permutation(np.concatenate([left, right])).astype(np.int64)


class PartitionEnv(gym.Env):
    """Two-way number partitioning, one number per step, with a terminal score in ``(0, 1]``.

    Observation (float32, ``3 N + 2``): numbers / their sum, side of each placed number (+-1, 0 if not yet
    placed), one-hot of the offered number, left and right sums / the total.
    ``reset(options={"numbers": x})`` plays a given instance.
    """

    def __init__(self, n_items: int = N_ITEMS) -> None:
        if n_items < 2 or n_items % 2:
            raise ValueError(f"n_items must be even and >= 2, got {n_items!r}")
        self.n_items = n_items
        self.observation_space = spaces.Box(-1.0, 1.0, (3 * n_items + 2,), np.float32)
        self.action_space = spaces.Discrete(2)
        self._x = np.ones(n_items, np.int64)
        self._side = np.zeros(n_items, np.float32)
        self._t = 0
        self._sums = [0, 0]

    def _obs(self) -> np.ndarray:
        n, total = self.n_items, float(self._x.sum())
        obs = np.zeros(3 * n + 2, np.float32)
        obs[:n] = self._x / total
        obs[n : 2 * n] = self._side
        if self._t < n:
            obs[2 * n + self._t] = 1.0
        obs[-2:] = np.array(self._sums) / total
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "numbers" in options:
            self._x = np.asarray(options["numbers"], np.int64)
        else:
            self._x = generate_numbers(self.np_random, self.n_items)
        self._side[:] = 0.0
        self._t = 0
        self._sums = [0, 0]
        return self._obs(), {}

    def step(self, action: int):
        a = int(action)
        self._sums[a] += int(self._x[self._t])
        self._side[self._t] = 1.0 if a else -1.0
        self._t += 1
        terminated = self._t == self.n_items
        reward, info = 0.0, {}
        if terminated:
            reward = (1 + min(self._sums)) / (1 + max(self._sums))
            info = {"reward": reward, "is_success": self._sums[0] == self._sums[1]}
        return self._obs(), reward, terminated, False, info


def evaluate(policy, instances: list[np.ndarray]) -> np.ndarray:
    env = PartitionEnv()
    scores = []
    for x in instances:
        obs, _ = env.reset(options={"numbers": x})
        done = False
        while not done:
            obs, score, done, _, _ = env.step(policy(obs))
        scores.append(score)
    return np.array(scores)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--timesteps", type=int, default=30_000, help="training steps per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--n-test", type=int, default=200, help="test instances")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the machine is shared)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    rng = np.random.default_rng(TEST_SEED)
    instances = [generate_numbers(rng) for _ in range(args.n_test)]
    rows = []
    for name, ranked in (("raw score (Rank-Free)", False), ("R2 alpha=75", True)):
        test, perfect, train, seconds = [], [], [], []
        for seed in args.seeds:
            start = time.perf_counter()
            env: gym.Env = Monitor(PartitionEnv())
            if ranked:
                env = RankedRewardWrapper(env, percentile=75.0, buffer_size=250, max_reward=1.0, seed=seed)
            model = PPO("MlpPolicy", env, n_steps=500, batch_size=100, n_epochs=4, gamma=1.0, ent_coef=0.01, seed=seed)
            model.learn(args.timesteps)
            seconds.append(time.perf_counter() - start)
            scores = evaluate(lambda obs, m=model: int(m.predict(obs, deterministic=True)[0]), instances)
            test.append(scores.mean())
            perfect.append(np.mean(scores == 1.0))
            train.append(np.mean([ep["r"] for ep in model.ep_info_buffer]))
            print(f"{name} seed={seed}: test {scores.mean():.4f}, train {train[-1]:.4f}, {seconds[-1]:.0f} s", flush=True)
        rows.append((name, np.array(test), np.array(perfect), np.array(train), float(np.mean(seconds))))

    print(f"\n{len(args.seeds)} seeds x {args.timesteps} timesteps, test set: {args.n_test} instances\n")
    print("| setting | test score, mean ± std over seeds | perfect split % | train score (last 100 eps) | s/run |")
    print("|---|---|---|---|---|")
    for name, test, perfect, train, sec in rows:
        print(
            f"| {name} | {test.mean():.4f} ± {test.std():.4f} | {100 * perfect.mean():.1f} | "
            f"{train.mean():.4f} ± {train.std():.4f} | {sec:.0f} |"
        )
    coin = np.random.default_rng(0)
    references = {
        "greedy: onto the lighter side (reference)": lambda obs: int(obs[-1] < obs[-2]),
        "random side (reference)": lambda obs: int(coin.integers(2)),
    }
    for name, policy in references.items():
        s = evaluate(policy, instances)
        print(f"| {name} | {s.mean():.4f} | {100 * np.mean(s == 1.0):.1f} | | |")


if __name__ == "__main__":
    main()

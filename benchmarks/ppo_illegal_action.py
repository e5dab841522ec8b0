"""Plain (mask-unaware) PPO on BinPack2D-v0 with 10 items under ``illegal_action="penalty"`` or ``"remap"``.

Prints the episodes' lengths, the mean reward of the first and last 100 training episodes, and the mean reward of
100 greedy test episodes (reset seeds 10,000 to 10,099) next to uniformly random legal play on the same instances.

Example (the figures in docs/ecosystem.md)::

    python benchmarks/ppo_illegal_action.py --mode remap --steps 30000
    python benchmarks/ppo_illegal_action.py --mode penalty --steps 30000
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor

import sb3_r2  # noqa: F401  (registers the envs)


def _play(env: gym.Env, seed: int, choose) -> float:
    obs, _ = env.reset(seed=seed)
    done, reward = False, 0.0
    while not done:
        obs, reward, terminated, truncated, _ = env.step(choose(obs))
        done = terminated or truncated
    return float(reward)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("penalty", "remap"), required=True, help="the env's illegal_action")
    p.add_argument("--steps", type=int, default=30_000, help="PPO training moves (default: 30000)")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    t = time.process_time()
    env = Monitor(gym.make("BinPack2D-v0", n_items=10, illegal_action=args.mode))
    kwargs = dict(n_steps=1024, batch_size=256, n_epochs=4, gamma=1.0, ent_coef=0.01, seed=0, device="cpu")
    model = PPO("MultiInputPolicy", env, **kwargs)
    model.learn(args.steps)
    rewards, lengths = np.array(env.get_episode_rewards()), np.array(env.get_episode_lengths())
    test = gym.make("BinPack2D-v0", n_items=10, illegal_action=args.mode)
    rng = np.random.default_rng(1)
    greedy = [_play(test, 10_000 + k, lambda obs: int(model.predict(obs, deterministic=True)[0])) for k in range(100)]
    legal = [_play(test, 10_000 + k, lambda obs: int(rng.choice(np.flatnonzero(obs["action_mask"])))) for k in range(100)]
    print(
        f"{args.mode}, {args.steps} moves: {len(rewards)} episodes of mean length {lengths.mean():.2f}; training reward "
        f"first 100 {rewards[:100].mean():.3f}, last 100 {rewards[-100:].mean():.3f}; greedy test {np.mean(greedy):.3f} "
        f"against random legal {np.mean(legal):.3f}; {time.process_time() - t:.0f} s CPU"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

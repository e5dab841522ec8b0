"""Episodes played past SB3's ``Monitor``, written to it as if they had been stepped through it.

R2Zero's self-play and search step ``env.unwrapped`` (they store and restore its states), so a ``Monitor`` around
the env sees no step, and its file (``Monitor(env, "logs/run")``, or rl-baselines3-zoo's ``monitor_dir``) keeps
only its header. :func:`record_episode` gives each ``Monitor`` what its own ``step`` would have recorded at the
end of the episode: its episode lists and step count, and one row through its own ``results_writer``
(``r`` the raw return rounded to 6 digits, ``l`` the length, ``t`` the seconds since the Monitor was made, and
its ``info_keywords`` from the last step's ``info``), so that ``load_results``, SB3's ``results_plotter`` and
``rl_zoo3.plots.plot_train`` read the games as any other algorithm's episodes.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

__all__ = ["env_monitors", "record_episode"]


def env_monitors(env: Any) -> list[Monitor]:
    """The ``Monitor`` wrappers of ``env``, outermost first; for a ``DummyVecEnv``, those of its first env."""
    if isinstance(env, DummyVecEnv):
        env = env.envs[0] if env.envs else None
    out: list[Monitor] = []
    while isinstance(env, gym.Wrapper):
        if isinstance(env, Monitor):
            out.append(env)
        env = env.env
    return out


def record_episode(monitor: Monitor, episode_return: float, length: int, info: dict[str, Any]) -> dict[str, Any]:
    """Record one finished episode in ``monitor`` as its ``step`` does, and return the row written.

    An ``info_keywords`` key missing from ``info`` is left empty in the row (``Monitor.step`` would raise: the
    game is over, and losing its row would be worse).

    :param monitor: the ``Monitor``.
    :param episode_return: the raw MDP return of the episode.
    :param length: its number of steps.
    :param info: the ``info`` of its last step.
    """
    elapsed = time.time() - monitor.t_start
    row: dict[str, Any] = {"r": round(float(episode_return), 6), "l": int(length), "t": round(elapsed, 6)}
    for key in monitor.info_keywords:
        if key in info:
            row[key] = info[key]
    monitor.episode_returns.append(float(episode_return))
    monitor.episode_lengths.append(int(length))
    monitor.episode_times.append(elapsed)
    monitor.total_steps += int(length)
    if monitor.results_writer is not None:
        monitor.results_writer.write_row(row)
    return row

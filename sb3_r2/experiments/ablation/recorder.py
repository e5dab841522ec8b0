"""The per-iteration record of the ablation's self-play games: reward bins (fig. 3) and :class:`GameRewardRecorder`."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["REWARD_BINS", "GameRewardRecorder", "reward_shares", "setting_label"]


#: Reward bins of fig. 3 as ``(label, low, high)``: ``low <= r < high``; the first bin is the optimum ``r = 1``.
REWARD_BINS: tuple[tuple[str, float, float], ...] = (
    ("1.0", 1.0 - 1e-9, np.inf),
    ("[0.95,1)", 0.95, 1.0 - 1e-9),
    ("[0.9,0.95)", 0.9, 0.95),
    ("[0.85,0.9)", 0.85, 0.9),
    ("[0.8,0.85)", 0.8, 0.85),
    ("<0.8", -np.inf, 0.8),
)
_BIN_KEYS = [f"share_{label}" for label, _, _ in REWARD_BINS]


def setting_label(percentile: float | None) -> str:
    """``"rank-free"`` or ``"rank-75"`` (``"rank-62.5"`` for non-integers)."""
    if percentile is None:
        return "rank-free"
    return f"rank-{percentile:g}"


def reward_shares(rewards: Sequence[float]) -> list[float]:
    """Share of ``rewards`` in each of :data:`REWARD_BINS` (sums to 1; zeros for no rewards)."""
    r = np.asarray(rewards, dtype=np.float64)
    if len(r) == 0:
        return [0.0] * len(REWARD_BINS)
    return [float(np.mean((r >= lo) & (r < hi))) for _, lo, hi in REWARD_BINS]


class GameRewardRecorder(BaseCallback):
    """Per iteration of :class:`~sb3_r2.r2zero.R2Zero`, the raw MDP rewards of the games self-play finished.

    An iteration is one ``on_rollout_start``/``on_rollout_end`` pair (the ``episodes_per_iteration``
    games); a game's reward is ``info["episode"]["r"]`` at its last move. :attr:`rows` gets one dict per
    iteration: ``iteration``, ``timesteps``, ``games``, ``mean_reward``, ``std_reward``, ``optimality``
    (share of games with reward 1, sec. 5.1), ``win_rate`` and ``threshold`` (the ranked-reward buffer's),
    ``seconds`` and the :data:`REWARD_BINS` shares; :attr:`rewards` keeps the raw rewards per iteration.

    :param verbose: 1 prints one line per iteration.
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.rows: list[dict[str, Any]] = []
        self.rewards: list[list[float]] = []
        self._current: list[float] = []
        self._t0 = 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()

    def _on_rollout_start(self) -> None:
        self._current = []

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done and "episode" in info:
                self._current.append(float(info["episode"]["r"]))
        return True

    def _on_rollout_end(self) -> None:
        r = np.asarray(self._current, dtype=np.float64)
        self.rewards.append(r.tolist())
        row: dict[str, Any] = {
            "iteration": len(self.rows) + 1,
            "timesteps": int(self.num_timesteps),
            "games": len(r),
            "mean_reward": float(r.mean()) if len(r) else float("nan"),
            "std_reward": float(r.std()) if len(r) else float("nan"),
            "optimality": float(np.mean(r >= 1.0 - 1e-9)) if len(r) else float("nan"),
            "win_rate": float(getattr(self.model, "_last_win_rate", float("nan"))),
            "threshold": float(getattr(self.model, "_last_threshold", float("nan"))),
            "seconds": time.perf_counter() - self._t0,
        }
        row.update(zip(_BIN_KEYS, reward_shares(r)))
        self.rows.append(row)
        if self.verbose:
            print(
                f"  iter {row['iteration']:3d}  moves {row['timesteps']:7d}  mean reward {row['mean_reward']:.4f}  "
                f"optimal {100 * row['optimality']:5.1f}%  threshold {row['threshold']:.4f}  {row['seconds']:.0f} s",
                flush=True,
            )

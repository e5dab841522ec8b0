"""Playing one episode of a bin-packing env with a move-choosing function (greedy networks, heuristics)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["play"]


def play(env: Any, items: np.ndarray, choose: Callable[[dict[str, np.ndarray]], int]) -> tuple[np.ndarray, np.ndarray, float]:
    """Play one episode of ``items`` in ``env`` (a ``BinPackEnv``), ``choose(obs)`` picking every move.

    :return: ``(positions, sizes, reward)`` of the final packing.
    """
    obs, _ = env.reset(options={"items": items})
    done, reward = False, 0.0
    while not done:
        obs, reward, done, _, _ = env.step(choose(obs))
    pos, size = env.packing()
    return pos, size, float(reward)

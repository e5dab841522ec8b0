"""A known packing (e.g. the generator's optimal one) turned into the environment's legal actions, and played."""

from __future__ import annotations

import numpy as np

from sb3_r2.envs.binpack import BinPackEnv

__all__ = ["action_for", "replay_packing"]


def action_for(env: BinPackEnv, position: np.ndarray, size: np.ndarray, item_shape: np.ndarray) -> int | None:
    """Index of the legal action that puts an item of ``item_shape`` (any item of equal shape) with
    rotated ``size`` at ``position``, or ``None`` if the candidate set has no such move."""
    key = sorted(np.asarray(item_shape).tolist())
    items = env.items
    for a, c in enumerate(env.candidates()):
        if c["position"] == list(position) and c["size"] == list(size) and sorted(items[c["item"]].tolist()) == key:
            return a
    return None


def replay_packing(env: BinPackEnv, items: np.ndarray, positions: np.ndarray, sizes: np.ndarray) -> tuple[float, dict]:
    """Play a packing through legal actions, placing items in (height, depth, width) order.

    :return: the terminal reward and ``info``.
    :raises ValueError: if some placement is not a legal action when its turn comes.
    """
    items, positions, sizes = (np.asarray(a, dtype=np.int64) for a in (items, positions, sizes))
    env.reset(options={"items": items})
    order = np.lexsort(positions.T)  # last key (the gravity axis) is primary
    reward, info = 0.0, {}
    for i in order:
        a = action_for(env, positions[i], sizes[i], items[i])
        if a is None:
            raise ValueError(
                f"placement of item {i} at {positions[i].tolist()} size {sizes[i].tolist()} is not a legal action"
            )
        _, reward, _, _, info = env.step(a)
    return float(reward), info

"""Uniformly random legal play: the floor every method must beat."""

from __future__ import annotations

import numpy as np

from sb3_r2.baselines import SolveOptions, SolveResult, play
from sb3_r2.envs.binpack import BinPackEnv

__all__ = ["solve"]


def solve(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    rng = np.random.default_rng(opts.seed)
    env = BinPackEnv.sized_for(dim, len(items), support=opts.support)
    pos, size, _ = play(env, items, lambda obs: int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    return SolveResult(pos, size)

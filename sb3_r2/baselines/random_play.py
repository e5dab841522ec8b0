"""Uniformly random legal play: the floor every method must beat."""

from __future__ import annotations

import numpy as np

from sb3_r2.baselines import SolveOptions, SolveResult
from sb3_r2.envs.binpack import BinPackEnv

__all__ = ["solve"]


def solve(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    rng = np.random.default_rng(opts.seed)
    env = BinPackEnv(dim=dim, n_items=len(items), support=opts.support)
    obs, _ = env.reset(options={"items": items})
    done = False
    while not done:
        obs, _, done, _, _ = env.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    pos, size = env.packing()
    return SolveResult(pos, size)

"""The Lego heuristic of Hu et al. as described in the R2 paper (appendix B, Algorithm "Lego").

Step 0: the item of largest volume, rotated so that ``l >= w >= h`` (x >= y >= z; 2D: x >= y), at the
origin. Then, repeatedly: among all candidate moves, find the one with the least wasted space
``1 - V_placed / V_bin`` in the minimal bin after the move; its item is placed next, at the candidate of
that item with the smallest bin cost (surface; perimeter in 2D). Ties go to less waste, then to the
lower action index. (The paper's formula writes ``argmin V_placed/V_bin``; minimising waste is what its
text and Hu et al. describe, so that is what we implement.)
"""

from __future__ import annotations

import time

import numpy as np

from sb3_r2.baselines import SolveOptions, SolveResult
from sb3_r2.common.progress import item_progress, show_progress
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.geometry import bin_cost, from_internal

__all__ = ["PROGRESS_MIN_ITEMS", "lego_action", "lego_pack", "solve"]

#: instances of this many items or more show progress by default (as ``ep``'s)
PROGRESS_MIN_ITEMS = 2000


def lego_action(env: BinPackEnv) -> int:
    """The Lego heuristic's move in the env's current state."""
    s = env.get_state()
    inst = s.inst
    items = inst.o_item[s.cand_row]
    if s.t == 0:
        big = int(np.argmax(inst.volumes))
        want = -np.sort(-inst.items[big])
        sizes = from_internal(inst.o_size[s.cand_row], env.dim)
        ok = np.flatnonzero(
            (inst.cls[items] == inst.cls[big]) & np.all(sizes == want, axis=1) & np.all(s.cand_pos == 0, axis=1)
        )
        if len(ok):
            return int(ok[0])
    ext = from_internal(s.cand_ext, env.dim).astype(np.float64)
    vol_after = s.placed_volume + inst.volumes[items]
    waste = 1.0 - vol_after / np.prod(ext, axis=1)
    cost = bin_cost(ext)
    best_item = items[int(np.argmin(waste))]
    idx = np.flatnonzero(items == best_item)
    return int(idx[np.lexsort((idx, waste[idx], cost[idx]))[0]])


def lego_pack(
    items: np.ndarray, dim: int, *, support: bool = True, deadline: float | None = None, show: bool | None = None
) -> tuple[np.ndarray, np.ndarray] | None:
    """The Lego packing ``(positions, sizes)`` of ``items``, or ``None`` once ``deadline`` (a
    ``time.perf_counter()`` value, checked between moves) has passed.

    :param show: progress on stderr, counting the items placed: True a bar, False none, None (the default) from
        :data:`PROGRESS_MIN_ITEMS` items a bar on a terminal, and elsewhere at any size a line every
        :data:`~sb3_r2.common.progress.PROGRESS_EVERY_S` seconds.
    """
    env = BinPackEnv.sized_for(dim, len(items), support=support, max_candidates=100_000)
    env.reset(options={"items": items})
    bar = None
    if show_progress(show, len(items), PROGRESS_MIN_ITEMS):
        bar = item_progress(len(items), "lego", "item", show=show)
    done = False
    try:
        while not done:
            if deadline is not None and time.perf_counter() > deadline:
                return None
            _, _, done, _, _ = env.step(lego_action(env))
            if bar is not None:
                bar.update()
    finally:
        if bar is not None:
            bar.close()
    return env.packing()


def solve(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """The Lego packing of ``items`` (``opts.support``; ``opts.extra["progress"]`` as ``show`` of :func:`lego_pack`)."""
    packed = lego_pack(items, dim, support=opts.support, show=opts.extra.get("progress"))
    assert packed is not None  # no deadline
    return SolveResult(*packed)

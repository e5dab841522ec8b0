"""``r2-cpsat`` (beyond the paper): the R2 packing handed to CP-SAT as a solution hint and upper bound.

R2 (MCTS guided by the trained network, :func:`sb3_r2.baselines.search_methods.solve_r2`) packs the instance first;
CP-SAT (:func:`sb3_r2.baselines.cpsat.solve_cpsat`, the paper's solver baseline, appendix B) then gets
the rest of the total time budget with that packing as a complete hint and its cost as an upper bound,
so the result is never worse than R2's. The pattern is ``ep-cpsat``'s
(:func:`sb3_r2.baselines.extreme_points.solve_ep_cpsat`) with R2 as the warm start.
"""

from __future__ import annotations

import time

import numpy as np

from sb3_r2.baselines import SolveOptions, SolveResult, method_defaults, search_methods
from sb3_r2.envs.geometry import packing_cost

__all__ = ["DEFAULT_TIME_LIMIT", "MIN_CPSAT_SECONDS", "solve"]

#: total seconds per instance (R2 and CP-SAT together) when ``opts.time_limit`` is ``None``
DEFAULT_TIME_LIMIT = 10.0
#: CP-SAT always gets at least this long, even when R2 used up the budget
MIN_CPSAT_SECONDS = 0.1



def solve(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """``r2`` first (``opts.simulations`` per move, ``opts.model``), then CP-SAT in the time left.

    ``opts.time_limit`` (default 10 s) covers both; R2 always completes (it is not time-limited), and
    CP-SAT gets ``max(0.1, time_limit - r2 seconds)``, ``opts.workers`` workers, the R2 packing as hint
    and its cost as upper bound. The CP-SAT packing is kept unless it is worse than R2's.

    :return: the packing; ``extra`` holds CP-SAT's extras (``source`` ``"cpsat"`` or ``"hint"``,
        ``optimal``, ``bound`` ...) plus ``r2_seconds``, ``r2_cost``, ``cpsat_seconds``, ``improved``
        (CP-SAT found a strictly cheaper packing than R2) and ``simulations``.
    """
    from sb3_r2.baselines.cpsat import solve_cpsat  # here: ortools is optional, get_method reports it missing

    opts = method_defaults("r2-cpsat", opts, dim=dim)
    total = DEFAULT_TIME_LIMIT if opts.time_limit is None else float(opts.time_limit)
    if not total > 0:
        raise ValueError(f"time_limit must be positive, got {opts.time_limit!r}")
    t0 = time.perf_counter()
    r2 = search_methods.solve_r2(items, dim, opts)
    r2_seconds = time.perf_counter() - t0
    r2_cost = packing_cost(r2.positions, r2.sizes)
    budget = max(MIN_CPSAT_SECONDS, total - r2_seconds)
    res = solve_cpsat(
        items,
        dim,
        time_limit=budget,
        workers=opts.workers,
        support=opts.support,
        hint=(r2.positions, r2.sizes),
        upper_bound=r2_cost,
        seed=opts.seed,
    )
    cost = packing_cost(res.positions, res.sizes)
    extra = {
        **res.extra,
        "r2_seconds": r2_seconds,
        "r2_cost": r2_cost,
        "cpsat_seconds": time.perf_counter() - t0 - r2_seconds,
        "improved": cost < r2_cost - 1e-9,
        "simulations": opts.simulations,
    }
    if cost > r2_cost:
        extra["source"] = "hint"
        return SolveResult(np.asarray(r2.positions), np.asarray(r2.sizes), extra)
    return SolveResult(np.asarray(res.positions), np.asarray(res.sizes), extra)

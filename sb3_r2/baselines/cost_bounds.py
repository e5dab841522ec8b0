"""Lower bounds on the bin cost ``C`` of any feasible packing, for instances whose optimum is unknown.

On instances without a perfect packing (``--generator uniform``) the ideal square/cube ``C*`` is not reachable, so
``C*/C`` alone does not say how far a packing is from the best one. A proved lower bound ``C_lb`` on the cost turns
into an upper bound ``C*/C_lb`` on the reward, and a method's gap to it, ``1 - C_lb/C``, bounds how much any method
could still gain on that instance. Two bounds, the second built on the first:

- :func:`combinatorial_bound`: the least cost of an integer bin that passes necessary conditions (a relaxation, cheap,
  exact integer arithmetic): its area/volume holds the items' total; every item fits in some rotation; and, per axis
  ``a``, the items too large to sit side by side across it (in every rotation that fits, each of their other sizes is
  over half the bin's extent, so the projections of any two of them on the other axes overlap) are stacked along
  ``a``: the sum of their least sizes along ``a`` is at most the bin's extent. This is the classic "large items"
  argument of Martello and Vigo's two-dimensional bin-packing bounds (Management Science 44(3), 1998), applied to the
  strip-like bins of the R2 paper's cost. Each condition holds for every bin that a packing fits in, so the least
  cost over the bins that pass it is at most the cost of any packing.
- :func:`proved_bound`: CP-SAT on the cheapest bins that pass, cheapest first: the fixed-bin feasibility model of
  :mod:`sb3_r2.baselines.cpsat` (the environment's constraints, support included when asked) proves bins infeasible,
  which raises the bound to the next cost; the first bin it cannot rule out within the budget ends the ladder. The
  budget is CP-SAT's *deterministic* time with one worker, so the bound does not depend on the machine's load and the
  same instance always gets the same bound.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from sb3_r2.common.files import write_json_atomic
from sb3_r2.envs.costs import ideal_cost, packing_cost
from sb3_r2.envs.geometry import bin_cost, total_volume
from sb3_r2.envs.instances import InstanceSet

__all__ = [
    "BoundResult",
    "admits",
    "bound_summary",
    "bounds_to_file",
    "candidate_bins",
    "combinatorial_bound",
    "proved_bound",
]

#: deterministic seconds of CP-SAT per instance in :func:`proved_bound` by default
DEFAULT_BOUND_TIME = 0.25
#: safety wall-clock cap per CP-SAT call, a multiple of its deterministic budget: one deterministic second took 6 CPU s
#: on the shared 2-core machine (about 20 wall s at load 8), so only a stalled process reaches it (the bound is then
#: weaker, never wrong)
WALL_PER_DETERMINISTIC_SECOND = 100.0
#: :func:`proved_bound`'s ladder lists bins up to this multiple of the combinatorial bound
LADDER_SPAN = 1.05


def _rotations(items: np.ndarray) -> np.ndarray:
    """Every item's rotations as one ``(N, R, dim)`` array (``R`` = 2 or 6), repeated rotations kept (harmless for
    "every rotation" and "least size" tests)."""
    items = np.asarray(items, dtype=np.int64)
    perms = list(itertools.permutations(range(items.shape[1])))
    return np.stack([items[:, list(p)] for p in perms], axis=1)


def admits(items: np.ndarray, ext: tuple[int, ...] | np.ndarray, rot: np.ndarray | None = None) -> bool:
    """Whether a bin of extents ``ext`` passes the necessary conditions of :func:`combinatorial_bound`.

    Every bin that some packing of ``items`` fits in passes (support or not), so a bin that fails holds no packing.
    The test is monotone: raising an extent never makes a passing bin fail.

    :param items: item dimensions, shape ``(N, dim)``.
    :param ext: the bin's extents, ``dim`` positive integers.
    :param rot: :func:`_rotations` of ``items``, when the caller tests many bins.
    """
    items = np.asarray(items, dtype=np.int64)
    e = np.asarray(ext, dtype=np.int64)
    dim = items.shape[1]
    if math.prod(int(v) for v in e) < total_volume(items):
        return False
    rot = _rotations(items) if rot is None else rot
    fits = np.all(rot <= e, axis=2)  # (N, R)
    if not fits.any(axis=1).all():
        return False
    big = np.max(rot, axis=2).max() + 1  # larger than any size: "no fitting rotation" for the min below
    for a in range(dim):
        others = [b for b in range(dim) if b != a]
        wide = np.all(2 * rot[:, :, others] > e[others], axis=2)  # (N, R): too wide to sit beside another wide one
        must_stack = np.all(wide | ~fits, axis=1)  # every fitting rotation is wide
        if not must_stack.any():
            continue
        least = np.where(fits, rot[:, :, a], big).min(axis=1)
        if int(least[must_stack].sum()) > int(e[a]):
            return False
    return True


def candidate_bins(
    items: np.ndarray, max_cost: int, *, support: bool = True, every: bool = True
) -> list[tuple[int, tuple[int, ...]]]:
    """The integer bins of cost at most ``max_cost`` that pass :func:`admits`, cheapest first.

    :param support: bins differ by which extent is vertical (the environment's gravity axis, the last): with
        ``True`` the horizontal extents are listed in decreasing order and the vertical one apart; with ``False``
        every extent permutation is the same bin and one per class is listed (decreasing extents).
    :param every: every such bin (what a proof that no packing costs less than some bin needs: a larger bin may
        hold a packing that a smaller one does not); ``False``: per choice of the other extents only the least
        last one, enough for the least cost.
    :return: ``(cost, extents)``, by cost and then by extents (decreasing).
    """
    items = np.asarray(items, dtype=np.int64)
    dim = items.shape[1]
    rot = _rotations(items)
    lo = int(items.min(axis=1).max())  # every extent holds some item's least side
    vol = total_volume(items)
    out: list[tuple[int, tuple[int, ...]]] = []

    def last_extents(head: tuple[int, ...], c_lo: int, c_hi: int, step: int, base: int) -> None:
        # admits is monotone in the last extent: past the least one that passes, every one does
        for c in range(c_lo, c_hi + 1):
            if admits(items, head + (c,), rot):
                out.extend((base + step * k, head + (k,)) for k in (range(c, c_hi + 1) if every else (c,)))
                return

    if dim == 2:
        for w in range(lo, max_cost - lo + 1):
            last_extents((w,), max(lo, -(-vol // w)), max_cost - w if support else min(w, max_cost - w), 1, w)
    else:
        e0 = lo
        while lo * lo + 2 * e0 * lo <= max_cost:
            for e1 in range(lo, e0 + 1):
                ab, s = e0 * e1, e0 + e1
                c_hi = (max_cost - ab) // s if support else min(e1, (max_cost - ab) // s)
                last_extents((e0, e1), max(lo, -(-vol // ab)), c_hi, s, ab)
            e0 += 1
    out.sort(key=lambda t: (t[0], tuple(-v for v in t[1])))
    return out


def _ideal_integer_cost(items: np.ndarray) -> int:
    """The cost of the least square/cube of integer side holding the items' volume (a bin that may not admit)."""
    dim = items.shape[1]
    vol = total_volume(items)
    side = max(1, math.isqrt(vol) if dim == 2 else round(vol ** (1 / 3)))
    while side**dim < vol:
        side += 1
    return int(bin_cost(np.full(dim, side)))


def combinatorial_bound(items: np.ndarray) -> int:
    """The least cost of an integer bin that passes :func:`admits`: a lower bound on the cost of every packing.

    :param items: item dimensions, shape ``(N, dim)``, ``dim`` 2 or 3.
    """
    items = np.asarray(items, dtype=np.int64)
    limit = _ideal_integer_cost(items)
    while True:  # some bin passes (the one around any packing), so doubling the limit ends
        bins = candidate_bins(items, limit, support=False, every=False)
        if bins:
            return bins[0][0]
        limit *= 2


@dataclass(frozen=True)
class BoundResult:
    """A proved lower bound on the cost of every feasible packing of an instance.

    :param bound: the bound (an integer cost).
    :param combinatorial: :func:`combinatorial_bound` alone.
    :param bins_refuted: bins CP-SAT proved infeasible on the way.
    :param complete: True when CP-SAT proved a bin of cost ``bound`` feasible, or the bound reached ``upper``: the
        bound is then the optimum.
    :param deterministic_time: CP-SAT's deterministic seconds spent.
    :param seconds: wall seconds spent.
    """

    bound: int
    combinatorial: int
    bins_refuted: int
    complete: bool
    deterministic_time: float
    seconds: float


def proved_bound(
    items: np.ndarray,
    *,
    time_limit: float = DEFAULT_BOUND_TIME,
    support: bool = True,
    upper: float | None = None,
    seed: int = 0,
) -> BoundResult:
    """A lower bound on the cost of every feasible packing: :func:`combinatorial_bound`, then raised by CP-SAT proving
    the cheapest passing bins infeasible (see the module docstring), within ``time_limit`` deterministic seconds.

    :param items: item dimensions, shape ``(N, dim)``.
    :param time_limit: CP-SAT's deterministic time for all bins together (one worker); 0: the combinatorial bound.
    :param support: the environment's centre-of-gravity support in the fixed-bin models (``True``, as the env; the
        bound is then on supported packings, which is what every method returns).
    :param upper: the cost of a known feasible packing: the ladder stops there (the bound is then that cost).
    :param seed: CP-SAT's random seed.
    :raises ValueError: a bad item array or time limit.
    """
    from ortools.sat.python import cp_model

    from sb3_r2.baselines.cpsat import _build_fixed

    t0 = time.perf_counter()
    items = np.asarray(items, dtype=np.int64)
    if items.ndim != 2 or items.shape[1] not in (2, 3) or len(items) == 0 or (items <= 0).any():
        raise ValueError(f"items must be positive integers of shape (N, 2) or (N, 3), got shape {items.shape}")
    if not time_limit >= 0 or not math.isfinite(time_limit):
        raise ValueError(f"time_limit must be a finite number >= 0, got {time_limit!r}")
    comb = combinatorial_bound(items)
    bound, refuted, complete, spent = comb, 0, False, 0.0
    cap = math.floor(upper + 1e-9) if upper is not None else None
    if cap is not None and bound >= cap:
        return BoundResult(bound, comb, 0, True, 0.0, time.perf_counter() - t0)
    if time_limit > 0:
        # a few seconds of CP-SAT climb a few bins, not 5 % of the cost: the ladder stops there (then the bound is
        # past it); a longer ladder would only cost its enumeration
        limit = math.ceil(LADDER_SPAN * comb)
        if cap is not None:
            limit = min(limit, cap)
        ladder = candidate_bins(items, limit, support=support)
        for cost, group in itertools.groupby(ladder, key=lambda t: t[0]):
            if cap is not None and cost >= cap:
                bound, complete = cap, True
                break
            bound = cost
            open_bin = False
            for _, ext in group:
                left = time_limit - spent
                if left <= 1e-3:
                    open_bin = True
                    break
                fx = _build_fixed(items, ext, support)
                if fx is None:  # some item fits in no rotation: cannot happen for a bin that passed admits
                    refuted += 1
                    continue
                solver = cp_model.CpSolver()
                prm = solver.parameters
                prm.num_workers = 1
                prm.random_seed = int(seed)
                prm.max_deterministic_time = left
                prm.max_time_in_seconds = WALL_PER_DETERMINISTIC_SECOND * max(left, 0.05)
                prm.catch_sigint_signal = False
                status = solver.solve(fx.model)
                spent += float(solver.deterministic_time)
                if status == cp_model.MODEL_INVALID:
                    raise RuntimeError(f"CP-SAT rejected the fixed-bin model: {fx.model.validate()}")
                if status == cp_model.INFEASIBLE:
                    refuted += 1
                    continue
                open_bin = True
                complete = status in (cp_model.OPTIMAL, cp_model.FEASIBLE)  # a packing of cost ``bound`` exists
                break
            if open_bin:
                break
        else:
            # every bin up to the ladder's limit refuted: every packing costs more (the next cost is unknown here)
            bound = limit + 1
            complete = cap is not None and bound >= cap
            bound = min(bound, cap) if cap is not None else bound
    return BoundResult(int(bound), comb, refuted, complete, spent, time.perf_counter() - t0)


def bounds_to_file(
    path: str, instances: InstanceSet, time_limit: float = DEFAULT_BOUND_TIME, *, support: bool = True
) -> dict[str, dict]:
    """:func:`proved_bound` of every instance, kept in the JSON file ``path`` as each one is done (atomically), so
    that an interrupted run resumes with the missing instances only.

    :return: ``{instance id: {"bound", "combinatorial", "bins_refuted", "complete", "deterministic_time",
        "cpu_seconds"}}`` in the instances' order.
    :raises ValueError: ``path`` holds bounds of other settings (another ``time_limit`` or ``support``), or is not
        a bounds file.
    """
    settings = {"time_limit": float(time_limit), "support": bool(support)}
    done: dict[str, dict] = {}
    if os.path.exists(path):
        with open(path) as f:
            try:
                got = json.load(f)
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}: not a bounds file ({e})") from None
        if not isinstance(got, dict) or not isinstance(got.get("instances"), dict):
            raise ValueError(f"{path}: not a bounds file (no 'instances' object)")
        if got.get("settings") != settings:
            raise ValueError(f"{path} holds bounds with settings {got.get('settings')}, not {settings}: use another folder")
        done = got["instances"]
    for iid, items in zip(instances.ids, instances.items):
        if iid in done:
            continue
        c0 = time.process_time()
        r = proved_bound(items, time_limit=time_limit, support=support)
        done[iid] = {
            "bound": r.bound,
            "combinatorial": r.combinatorial,
            "bins_refuted": r.bins_refuted,
            "complete": r.complete,
            "deterministic_time": r.deterministic_time,
            "cpu_seconds": time.process_time() - c0,
        }
        write_json_atomic(path, {"settings": settings, "instances": done}, indent=1)
    return {iid: done[iid] for iid in instances.ids}


def bound_summary(solutions: list) -> str | None:
    """``sb3-r2 solve``'s line on the lower bounds that solutions carry (``extra["bound"]``, written by the CP-SAT
    methods, :func:`sb3_r2.baselines.cpsat.solve_cpsat`): how many instances have one, the mean reward bound
    ``C*/C_lb``, the mean gap ``1 - C_lb/C`` of the packings CP-SAT found and how many it proved optimal, and,
    plainly, on how many it found no packing (those score 0 unless the method had a packing of its own as hint).

    :param solutions: :class:`~sb3_r2.envs.instances.Solution` objects of one file.
    :return: the line, or ``None`` when no solution carries a bound (every method but CP-SAT's).
    """
    bounded = [s for s in solutions if s.extra.get("bound") is not None]
    if not bounded:
        return None
    dim = bounded[0].sizes.shape[1]
    reward_bounds, gaps, optimal, fallback, hint = [], [], 0, 0, 0
    for s in bounded:
        lb = float(s.extra["bound"])
        # the rotated sizes hold the items' volume, so C* needs no instances file
        reward_bounds.append(ideal_cost(total_volume(s.sizes), dim) / lb)
        if s.extra.get("objective") is None:
            fallback += s.extra.get("feasible", True) is False
            hint += s.extra.get("feasible", True) is not False
            continue
        gaps.append(1.0 - lb / packing_cost(s.positions, s.sizes))
        optimal += bool(s.extra.get("optimal"))
    n = len(solutions)
    line = f"proved lower bound C_lb on the cost of {len(bounded)} of {n} instances, reward at most C*/C_lb = "
    line += f"{np.mean(reward_bounds):.4f} (mean)"
    if gaps:
        line += f"; gap 1 - C_lb/C {np.mean(gaps):.4f} (mean of {len(gaps)} CP-SAT packings), {optimal} proved optimal"
    if fallback or hint:
        line += f"; CP-SAT found no packing on {fallback + hint} of {n}"
        if fallback:
            line += f" ({fallback} scored 0: the file holds Lego's packing, marked feasible: false)"
        if hint:
            line += f" ({hint} kept the method's own packing)"
    return line

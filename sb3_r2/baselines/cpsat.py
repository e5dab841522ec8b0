"""Exact baseline: OR-Tools CP-SAT with exactly the environment's constraints (appendix B, "Gurobi Solver").

The paper's solver baseline is an integer program "with exactly the same constraints as the reinforcement
learning environments", given a time limit, reporting the best feasible packing found. This is that model
for CP-SAT:

- every item gets integer corner coordinates and one of its distinct rotations (booleans, at most one per
  non-identity rotation); its sizes are linear in those booleans;
- the bin extents ``E`` (``W, H`` in 2D, ``L, W, H`` in 3D) bound every item's far face; the objective is
  the bin cost ``W + H`` (2D) or ``LW + WH + LH`` (3D, products via ``AddMultiplicationEquality``);
- no overlap: ``AddNoOverlap2D`` in 2D; in 3D, per pair, "separated along some axis" (six literals);
- centre-of-gravity support (``support=True``): item ``i`` is on the floor, or rests on some ``j``
  (``s_ij``: ``z_i == z_j + h_j`` and ``2 x_j <= 2 x_i + w_i <= 2 (x_j + w_j)``, same along ``y`` in 3D),
  the closed-footprint rule of :func:`sb3_r2.envs.geometry.check_packing`;
- redundant constraints, which make the model strong: cumulative relaxations along every axis (the items
  crossing a line/plane fit in the bin's cross-section), ``prod(E) >= total volume``, and the cost's lower
  bound computed here by enumeration (so an ideal packing is proved optimal the moment it is found);
- bounds from a quick heuristic: the Lego packing's cost (or the hint's) bounds the objective and hence
  every extent;
- symmetry breaking that keeps an optimal packing: the largest item has its centre in the lower half of
  the bin along each horizontal axis (mirroring a packing horizontally keeps it supported); in 3D also
  ``L >= W`` (so does swapping the horizontal axes). Ordering identical items by position is also valid
  but was measured to hurt badly (2D, 50 items: optimal in ~8 s without it, no packing at all in 20 s
  with it), as it fights the search and LNS, so it is left out.

In 3D this optimisation model is weak (the products of the extents propagate poorly: at 20 items it
stalled at a bin of cost 314, reward 0.955, or worse, in 30 s), so it runs last. First comes *bin
enumeration*: a bin of fixed extents turns the problem into a feasibility model with no multiplication and
fixed domains (:func:`_build_fixed`: same constraints, only the rotations that fit, constant cumulative
capacities, stronger symmetry breaking), which CP-SAT solves far more easily. The candidate bins
(:func:`_bins`: one per symmetry class, volume at least the items') are tried in this order, each with a
share of the time limit: (0) a bin with 60 % spare volume (``ROOMY_SLACKS``, up to ``ROOMY_SHARE``), so
that even a limit of a few seconds at 30-50 items ends with a packing (such a bin takes 0.1-2.5 s there,
a near-full one far longer); (1) the least-cost bins (up to ``FIXED_BIN_SHARE``): a packing there is
optimal and returned at once; (2) a bin with little spare volume (the cheapest with 10 % spare, else 30 %,
...) for a good packing; (3) ever cheaper bins, roomiest first, each for ``LADDER_STEP`` of the time,
until ``LADDER_END``. Bins no cheaper than the best packing so far (or the hint) are skipped. Bins
proved infeasible raise the lower bound (the cheapest bin not proved infeasible);
when it meets the best packing's cost that packing is optimal. The optimisation model then gets the rest
of the time with the best packing as its complete hint (in 3D without one, the Lego packing) and that
lower bound. 2D keeps the optimisation model alone, which is already strong there.

Measured with ``benchmarks/bench_cpsat.py`` (2 workers, generated instances of side 10, seed 0, load 1-2
unless said), with support: 3D at 10 items all 10 proved optimal in 0.21 s on average (0.31 CPU s), by the
first least-cost bin (``--count 10 --time-limit 5``); 3D at 20 items, 30 s: 2 of 5 proved optimal (in 0.7
and 4.9 s), the others at 0.955-0.968, mean 0.977 (the reference this model had to match: 1-3 of 5 and
about 0.97); before the bin enumeration 0 of 5 and mean 0.942. Without support, 3D at 50 items, 30 s:
0.943-0.952, mean 0.946 (reference 0.94-0.955). 2D, whose model is unchanged, is proved optimal at
10/20/30/50 items in 0.15/0.6/1.0/8 s at load 5-8 (0.1/0.4/0.65/5.3 CPU s; about 4 s at 50 items on an
idle machine). With the short limits of an equal-time benchmark (R2's time, 10 instances each), the roomy
first bin matters: 3D-20/30/50 in 1.9/2.4/6.4 s gave 0.915/0.357/0.286 with it and 0.885/0/0 without.
Commands: ``python benchmarks/bench_cpsat.py --dim 3 --n-items 20 --count 5 --time-limit 30 --workers 2``
(``--n-items 10 --count 10 --time-limit 5``; ``--n-items 50 --no-support``; ``--dim 2 --n-items 10 20 30
50``).

If CP-SAT finds no packing in time, the result is the hint when one was given (``extra["feasible"]``
True, ``extra["source"] == "hint"``); otherwise it is the Lego heuristic's packing with
``extra["feasible"]`` **False**: a complete, checkable packing, but *not* a solver result. The paper
scores a solver that found nothing as reward 0, and so should every benchmark that reads this result.

Whatever the search found, ``extra["bound"]`` is the best lower bound on the cost of every feasible packing that
the run proved: the largest of the volume bound (:func:`cost_lower_bound`), the cheapest bin the enumeration did
not refute, and CP-SAT's own objective bound (which is 0 when it stopped before presolve ended, so it is never
used alone). On instances without a perfect packing (``--generator uniform``) this bound, not ``C*``, is what
says how far a packing may be from the optimum; a packing whose cost meets it is marked ``optimal``.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ortools.sat.python import cp_model

from sb3_r2.baselines import SolveOptions, SolveResult, lego
from sb3_r2.envs.geometry import (
    bin_cost,
    check_item_sides,
    check_packing,
    item_volumes,
    orientations,
    packing_cost,
    total_volume,
)

__all__ = ["DEFAULT_TIME_LIMIT", "cost_lower_bound", "solve", "solve_cpsat"]

DEFAULT_TIME_LIMIT = 10.0
ROOMY_SHARE = 0.4  # 3D: the time limit's share, at most, for a first packing in a roomy bin
ROOMY_SLACKS = (1.6, 2.0)  # 3D: spare volume of those roomy bins (1.6: 60 % more than the items')
FIXED_BIN_SHARE = 0.25  # 3D: share of the time limit, at most, for the least-cost bins
LADDER_START = 0.25  # 3D: share for a roomy bin's first packing
LADDER_STEP = 0.1  # 3D: share for each cheaper bin after it
LADDER_END = 0.85  # 3D: the bin enumeration ends by this share; the optimisation model has the rest
# Enumerations whose size grows with the coordinates (not with the item count) are bounded, so that large
# sides cost neither memory nor time: past these sizes the bounds fall back to closed forms (valid, looser)
# and the 3D bin enumeration is skipped. Instances cut from a side-10 cube stay far below them.
MAX_EXTENT_RANGE = 2000  # extents enumerated per axis by _feasible_extents (3D: squared; 2D: this x 1000)
MAX_BIN_STEPS = 1_000_000  # (e0, e1) pairs and bins visited by _bins

_cost = packing_cost  # the name this module used for it before it became one function in geometry


def _feasible_extents(items: np.ndarray, ub_cost: float | None = None) -> tuple[int, int, int]:
    """Least cost, and least and greatest single extent, over integer bins that could hold the items.

    A bin qualifies when each extent is at least the largest smallest side of an item, its area/volume
    is at least the items' total, and its cost is at most ``ub_cost`` (default: the cost of the least
    qualifying square/cube, so the least cost is always among those enumerated). The cost is symmetric
    in the extents, so one range serves every axis.

    :return: ``(least cost, least extent, greatest extent)``; when no bin qualifies, the least cost
        exceeds ``ub_cost``. When the extents span more than :data:`MAX_EXTENT_RANGE` values (large
        sides), a closed-form lower bound on the least cost and ``[lo, hi]`` instead (valid, looser).
    """
    items = np.asarray(items, dtype=np.int64)
    dim = items.shape[1]
    vol = total_volume(items)
    lo = int(items.min(axis=1).max())
    if ub_cost is None:
        side = max(lo, math.isqrt(vol) if dim == 2 else round(vol ** (1 / 3)))
        while side**dim < vol:
            side += 1
        ub_cost = 2 * side if dim == 2 else 3 * side * side
    ub = math.floor(ub_cost + 1e-9)
    # an extent beyond hi costs more than ub even with the others at their least
    hi = max(lo, ub - lo if dim == 2 else (ub - lo * lo) // (2 * lo))
    if hi - lo >= MAX_EXTENT_RANGE * (1000 if dim == 2 else 1):
        # the real minimum over all bins of area/volume at least ``vol`` (2 sqrt(V), 3 V^(2/3)) bounds the
        # least integer cost from below; [lo, hi] bounds every extent
        least = math.floor((2.0 * math.sqrt(vol) if dim == 2 else 3.0 * vol ** (2.0 / 3.0)) * (1.0 - 1e-12))
        return max(least, dim * lo ** (dim - 1)), lo, hi
    e = np.arange(lo, hi + 1, dtype=np.int64)
    if dim == 2:
        other = np.maximum(lo, -(-vol // e))  # least other extent for each extent e
        cost = e + other
        ok = cost <= ub
        if not ok.any():
            return int(cost.min()), lo, lo
        return int(cost.min()), int(min(e[ok].min(), other[ok].min())), int(max(e[ok].max(), (ub - e[ok]).max()))
    a, b = np.meshgrid(e, e, indexing="ij")
    ab = a * b
    c = np.maximum(lo, -(-vol // ab))  # least third extent for each pair
    cost = ab + (a + b) * c
    ok = cost <= ub
    if not ok.any():
        return int(cost.min()), lo, lo
    c_top = (ub - ab[ok]) // (a[ok] + b[ok])
    return int(cost.min()), int(min(a[ok].min(), c[ok].min())), int(max(a[ok].max(), c_top.max()))


def cost_lower_bound(items: np.ndarray) -> int:
    """Least bin cost over integer extents whose area/volume holds the items (an admissible bound).

    :param items: item dimensions, shape ``(N, dim)``.
    :return: ``min W + H`` s.t. ``W H >= A`` (2D) or ``min LW + WH + LH`` s.t. ``L W H >= V`` (3D), every
        extent at least the largest smallest side of an item.
    """
    return _feasible_extents(items)[0]


@dataclass
class _Model:
    """A built CP-SAT model and the variables needed to read a packing back or to hint one."""

    model: cp_model.CpModel
    dim: int
    orient: list[np.ndarray]  # per item, its distinct rotations (R_i, dim)
    rot: list[list[Any]]  # per item, booleans for rotations 1..R_i-1 (rotation 0 when all are false)
    pos: list[list[Any]]  # per item, dim coordinate variables
    ext: list[Any]  # dim extent variables
    products: list[tuple[Any, int, int]] = field(default_factory=list)  # (var, axis a, axis b): var == E_a * E_b
    volume: Any = None
    floor: dict[int, Any] = field(default_factory=dict)
    rests: dict[tuple[int, int], Any] = field(default_factory=dict)  # (i, j): i rests on j
    sep: dict[tuple[int, int, int], Any] = field(default_factory=dict)  # (i, j, axis): i before j along axis
    sized: dict[tuple[int, int], tuple[Any, Any]] = field(default_factory=dict)  # (i, axis): (size, far face) vars
    areas: dict[tuple[int, int], Any] = field(default_factory=dict)  # (i, axis): cross-section area var (3D)
    anchor: int | None = None  # item whose centre is in the lower half of the horizontal axes

    def size_expr(self, i: int, a: int) -> Any:
        o = self.orient[i]
        return int(o[0, a]) + sum(int(o[r, a] - o[0, a]) * v for r, v in enumerate(self.rot[i], start=1))


def _build(
    items: np.ndarray, support: bool, ub_cost: int, *, symmetry: bool = True, redundant: bool = True, lb_cost: int = 0
) -> _Model:
    items = np.asarray(items, dtype=np.int64)
    n, dim = items.shape
    g = dim - 1
    m = cp_model.CpModel()
    least, e_lo, e_hi = _feasible_extents(items, ub_cost)
    lb_cost = max(int(lb_cost), least)
    lb_e = np.full(dim, e_lo, dtype=np.int64)
    ub_e = [e_hi] * dim
    ext = [m.new_int_var(int(lb_e[a]), ub_e[a], f"E{a}") for a in range(dim)]
    orient = [orientations(it) for it in items]
    rot = []
    for i, o in enumerate(orient):
        lits = [m.new_bool_var(f"r{i}_{r}") for r in range(1, len(o))]
        if len(lits) > 1:
            m.add_at_most_one(lits)
        rot.append(lits)
    pos = []
    for i in range(n):
        smin = int(items[i].min())
        pos.append([m.new_int_var(0, max(0, ub_e[a] - smin), f"p{i}_{a}") for a in range(dim)])
    mdl = _Model(m, dim, orient, rot, pos, ext)
    # Interval variables need affine start, size and end, so rotated sizes and far faces get variables.
    size: list[list[Any]] = []
    ivl = []
    for i in range(n):
        size.append([])
        ivl.append([])
        for a in range(dim):
            vals = sorted({int(v) for v in orient[i][:, a]})
            if len(vals) == 1:
                sv = vals[0]
                ev = pos[i][a] + sv
            else:
                sv = m.new_int_var_from_domain(cp_model.Domain.from_values(vals), f"s{i}_{a}")
                m.add(sv == mdl.size_expr(i, a))
                ev = m.new_int_var(vals[0], ub_e[a], f"e{i}_{a}")
                m.add(ev == pos[i][a] + sv)
                mdl.sized[i, a] = (sv, ev)
            size[i].append(sv)
            ivl[i].append(m.new_interval_var(pos[i][a], sv, ev, f"I{i}_{a}"))
            m.add(pos[i][a] + sv <= ext[a])

    # Objective.
    if dim == 2:
        cost = ext[0] + ext[1]
        if redundant:
            area = m.new_int_var(int(lb_e[0] * lb_e[1]), ub_e[0] * ub_e[1], "area")
            m.add_multiplication_equality(area, [ext[0], ext[1]])
            m.add(area >= total_volume(items))
            mdl.volume = area
    else:
        for a, b in ((0, 1), (1, 2), (0, 2)):
            p = m.new_int_var(int(lb_e[a] * lb_e[b]), ub_e[a] * ub_e[b], f"E{a}E{b}")
            m.add_multiplication_equality(p, [ext[a], ext[b]])
            mdl.products.append((p, a, b))
        cost = sum(p for p, _, _ in mdl.products)
        # (a volume beyond int64, from sides near MAX_ITEM_SIDE, would make the model invalid)
        if redundant and math.prod(ub_e) < 2**62:
            vol = m.new_int_var(math.prod(int(v) for v in lb_e), math.prod(ub_e), "vol")
            m.add_multiplication_equality(vol, [mdl.products[0][0], ext[2]])
            m.add(vol >= total_volume(items))
            mdl.volume = vol
    m.add(cost <= ub_cost)
    m.add(cost >= lb_cost)
    m.minimize(cost)

    # No overlap; two items too long to sit side by side along an axis in any bin within the bounds never do.
    mdl.sep = _add_no_overlap(
        m, pos, size, ivl, lambda i, j, a: int(items[i].min() + items[j].min()) > ub_e[a], at_most_one=True
    )
    if redundant:
        # Items crossing a line (plane) along one axis fit in the bin's cross-section there.
        if dim == 2:
            for a in range(2):
                m.add_cumulative([ivl[i][a] for i in range(n)], [size[i][1 - a] for i in range(n)], ext[1 - a])
        else:
            for a in range(3):
                b, c = (k for k in range(3) if k != a)
                cap = next(p for p, u, v in mdl.products if {u, v} == {b, c})
                dem = []
                for i in range(n):
                    o = orient[i]
                    area = o[:, b] * o[:, c]
                    vals = sorted({int(v) for v in area})
                    if len(vals) == 1:
                        dem.append(vals[0])
                        continue
                    # demands must be affine too
                    d = m.new_int_var_from_domain(cp_model.Domain.from_values(vals), f"A{i}_{a}")
                    m.add(d == int(area[0]) + sum(int(area[r] - area[0]) * v for r, v in enumerate(rot[i], start=1)))
                    mdl.areas[i, a] = d
                    dem.append(d)
                m.add_cumulative([ivl[i][a] for i in range(n)], dem, cap)

    # Centre-of-gravity support; two items too long to stack in any bin within the bounds never are.
    if support:
        mdl.floor, mdl.rests = _add_support(
            m, pos, size, mdl.sep, lambda i, j: int(items[i].min() + items[j].min()) > ub_e[g]
        )

    if symmetry:
        k = int(np.argmax(item_volumes(items)))
        mdl.anchor = k
        for a in range(g):
            m.add(2 * pos[k][a] + size[k][a] <= ext[a])
        if dim == 3:
            m.add(ext[0] >= ext[1])
    return mdl


def _add_no_overlap(
    m: cp_model.CpModel,
    pos: list[list[Any]],
    size: list[list[Any]],
    ivl: list[list[Any]],
    apart_impossible: Any,
    *,
    at_most_one: bool,
) -> dict[tuple[int, int, int], Any]:
    """No two items overlap: ``AddNoOverlap2D`` in 2D; in 3D, per pair, "``u`` before ``v`` along some axis".

    :param apart_impossible: ``(i, j, axis) -> bool``, True when ``i`` and ``j`` can never sit side by side
        along ``axis`` (that axis gets no literals).
    :param at_most_one: also forbid "both before each other" per pair and axis (a redundant constraint).
    :return: the separation literals ``{(u, v, axis): b}`` (3D; empty in 2D).
    """
    n, dim = len(pos), len(pos[0])
    sep: dict[tuple[int, int, int], Any] = {}
    if dim == 2:
        m.add_no_overlap_2d([ivl[i][0] for i in range(n)], [ivl[i][1] for i in range(n)])
        return sep
    for i in range(n):
        for j in range(i + 1, n):
            lits = []
            for a in range(3):
                if apart_impossible(i, j, a):
                    continue
                pair = []
                for u, v in ((i, j), (j, i)):
                    b = m.new_bool_var(f"sep{u}_{v}_{a}")
                    m.add(pos[u][a] + size[u][a] <= pos[v][a]).only_enforce_if(b)
                    sep[u, v, a] = b
                    pair.append(b)
                if at_most_one:
                    m.add_at_most_one(pair)
                lits += pair
            m.add_bool_or(lits)
    return sep


def _add_support(
    m: cp_model.CpModel, pos: list[list[Any]], size: list[list[Any]], sep: dict[tuple[int, int, int], Any], cannot_stack: Any
) -> tuple[dict[int, Any], dict[tuple[int, int], Any]]:
    """Centre-of-gravity support: every item is on the floor or rests on some ``j`` (``s_ij``: its bottom on
    ``j``'s top and the centre of its footprint within ``j``'s closed footprint).

    :param sep: the separation literals of :func:`_add_no_overlap` (3D): resting on ``j`` implies being above
        it and overlapping it horizontally.
    :param cannot_stack: ``(i, j) -> bool``, True when ``i`` can never rest on ``j`` (no literal for the pair).
    :return: ``(floor literal per item, s_ij per pair)``.
    """
    n, dim = len(pos), len(pos[0])
    g = dim - 1
    floor: dict[int, Any] = {}
    rests: dict[tuple[int, int], Any] = {}
    for i in range(n):
        f = m.new_bool_var(f"floor{i}")
        m.add(pos[i][g] == 0).only_enforce_if(f)
        m.add(pos[i][g] >= 1).only_enforce_if(~f)
        floor[i] = f
        lits = [f]
        for j in range(n):
            if j == i or cannot_stack(i, j):
                continue
            s = m.new_bool_var(f"on{i}_{j}")
            m.add(pos[i][g] == pos[j][g] + size[j][g]).only_enforce_if(s)
            for a in range(g):
                c2 = 2 * pos[i][a] + size[i][a]
                m.add(2 * pos[j][a] <= c2).only_enforce_if(s)
                m.add(c2 <= 2 * pos[j][a] + 2 * size[j][a]).only_enforce_if(s)
            if dim == 3:
                if (j, i, g) in sep:
                    m.add_implication(s, sep[j, i, g])
                for a in range(g):
                    for key in ((i, j, a), (j, i, a)):
                        if key in sep:
                            m.add_implication(s, ~sep[key])
            rests[i, j] = s
            lits.append(s)
        m.add_bool_or(lits)
    return floor, rests


def _bins(items: np.ndarray, support: bool, ub_cost: int) -> list[tuple[int, int, tuple[int, ...]]]:
    """Every bin of cost at most ``ub_cost`` that could hold the items, one per symmetry class, cheapest first.

    A bin's extents are each at least the largest smallest side of an item and its volume holds the
    items' total. Extents are listed with ``L >= W`` (the horizontal axes may be swapped), and without
    support also ``W >= H`` (then every axis permutation is a symmetry); 3D only.

    :return: ``(cost, volume, extents)`` sorted by cost, then by volume (roomiest first); empty when
        there are more than :data:`MAX_BIN_STEPS` to visit.
    """
    items = np.asarray(items, dtype=np.int64)
    vol = total_volume(items)
    least, lo, hi = _feasible_extents(items, ub_cost)
    out: list[tuple[int, int, tuple[int, ...]]] = []
    if least > ub_cost:
        return out
    if (hi - lo + 1) * (hi - lo + 2) // 2 > MAX_BIN_STEPS:
        return []  # too many bins to enumerate (large sides): the optimisation model alone
    steps = 0
    for e0 in range(lo, hi + 1):
        for e1 in range(lo, e0 + 1):
            ab, ss = e0 * e1, e0 + e1
            c_lo = max(lo, -(-vol // ab))
            c_hi = min(hi, (ub_cost - ab) // ss, e1 if not support else hi)
            steps += 1 + max(0, c_hi - c_lo + 1)
            if steps > MAX_BIN_STEPS:
                return []  # too many bins to enumerate (large sides): the optimisation model alone
            for e2 in range(c_lo, c_hi + 1):
                out.append((ab + ss * e2, ab * e2, (e0, e1, e2)))
    out.sort(key=lambda t: (t[0], -t[1], t[2]))
    return out


def _least_cost_bins(items: np.ndarray, support: bool) -> tuple[int, list[tuple[int, ...]]]:
    """The least cost of :func:`cost_lower_bound` and every bin of :func:`_bins` of that cost (3D)."""
    lb = cost_lower_bound(items)
    return lb, [e for _, _, e in _bins(items, support, lb)]


@dataclass
class _Fixed:
    """The fixed-bin feasibility model: positions and sizes to read a packing back."""

    model: cp_model.CpModel
    pos: list[list[Any]]
    size: list[list[Any]]


def _build_fixed(items: np.ndarray, ext: tuple[int, ...], support: bool, *, symmetry: bool = True) -> _Fixed | None:
    """Feasibility model "the items fit in a bin of extents ``ext``", the same constraints as :func:`_build`.

    With the bin fixed there is no multiplication and every domain is fixed: rotations that do not fit
    are dropped (one boolean per allowed rotation, exactly one true), cumulative relaxations have constant
    capacities, and the symmetry breaking is stronger: the largest item's centre is in the lower half
    along every axis that may be mirrored (the horizontal ones; all without support) and, along axes of
    equal extent that may be permuted, its centre coordinates are ordered.

    :return: the model, or ``None`` when some item fits in no rotation (the bin is infeasible).
    """
    items = np.asarray(items, dtype=np.int64)
    n, dim = items.shape
    g = dim - 1
    E = [int(e) for e in ext]
    m = cp_model.CpModel()
    orient, rot, pos, size, ivl = [], [], [], [], []
    for i in range(n):
        o = orientations(items[i])
        o = o[np.all(o <= np.array(E), axis=1)]
        if len(o) == 0:
            return None
        orient.append(o)
        lits = [m.new_bool_var(f"r{i}_{r}") for r in range(len(o))]
        m.add_exactly_one(lits)
        rot.append(lits)
        ps, ss, iv = [], [], []
        for a in range(dim):
            vals = sorted({int(v) for v in o[:, a]})
            p = m.new_int_var(0, E[a] - vals[0], f"p{i}_{a}")
            if len(vals) == 1:
                sv: Any = vals[0]
                iv.append(m.new_fixed_size_interval_var(p, sv, f"I{i}_{a}"))
            else:
                sv = m.new_int_var_from_domain(cp_model.Domain.from_values(vals), f"s{i}_{a}")
                m.add(sv == sum(int(o[r, a]) * v for r, v in enumerate(lits)))
                ev = m.new_int_var(vals[0], E[a], f"e{i}_{a}")
                iv.append(m.new_interval_var(p, sv, ev, f"I{i}_{a}"))
            m.add(p + sv <= E[a])
            ps.append(p)
            ss.append(sv)
        pos.append(ps)
        size.append(ss)
        ivl.append(iv)
    least = [o.min(axis=0) for o in orient]  # per item and axis, its least size over the allowed rotations
    sep = _add_no_overlap(m, pos, size, ivl, lambda i, j, a: int(least[i][a] + least[j][a]) > E[a], at_most_one=False)
    for a in range(dim):
        rest = [k for k in range(dim) if k != a]
        dem = []
        for i in range(n):
            area = np.prod(orient[i][:, rest], axis=1)
            vals = sorted({int(v) for v in area})
            if len(vals) == 1:
                dem.append(vals[0])
                continue
            d = m.new_int_var_from_domain(cp_model.Domain.from_values(vals), f"A{i}_{a}")
            m.add(d == sum(int(area[r]) * v for r, v in enumerate(rot[i])))
            dem.append(d)
        m.add_cumulative([ivl[i][a] for i in range(n)], dem, math.prod(E[k] for k in rest))
    if support:
        _add_support(m, pos, size, sep, lambda i, j: int(least[i][g] + least[j][g]) > E[g])
    if symmetry:  # mirror images along the free axes, and permutations of free axes of equal extent
        free = list(range(g)) if support else list(range(dim))
        k = int(np.argmax(item_volumes(items)))
        centre = [2 * pos[k][a] + size[k][a] for a in range(dim)]
        for a in free:
            m.add(centre[a] <= E[a])
        for a, b in zip(free, free[1:]):
            if E[a] == E[b]:
                m.add(centre[a] <= centre[b])
    return _Fixed(m, pos, size)


def _canonical(mdl: _Model, positions: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The packing moved by the symmetries that :func:`_build` breaks, so that it satisfies the model."""
    pos = np.array(positions, dtype=np.int64)
    siz = np.array(sizes, dtype=np.int64)
    dim = mdl.dim
    if dim == 3 and mdl.anchor is not None:
        e = (pos + siz).max(axis=0)
        if e[0] < e[1]:
            pos = pos[:, [1, 0, 2]]
            siz = siz[:, [1, 0, 2]]
    e = (pos + siz).max(axis=0)
    if mdl.anchor is not None:
        k = mdl.anchor
        for a in range(dim - 1):
            if 2 * pos[k, a] + siz[k, a] > e[a]:
                pos[:, a] = e[a] - pos[:, a] - siz[:, a]
    return pos, siz


def _hint(mdl: _Model, positions: np.ndarray, sizes: np.ndarray) -> None:
    """Hint every model variable from a feasible packing (a complete hint needs no repair)."""
    m = mdl.model
    pos, siz = _canonical(mdl, positions, sizes)
    dim = mdl.dim
    g = dim - 1
    n = len(pos)
    lo, hi = pos, pos + siz
    e = hi.max(axis=0)
    for i in range(n):
        r = int(np.flatnonzero(np.all(mdl.orient[i] == siz[i], axis=1))[0])
        for k, v in enumerate(mdl.rot[i], start=1):
            m.add_hint(v, int(k == r))
        for a in range(dim):
            m.add_hint(mdl.pos[i][a], int(pos[i, a]))
            if (i, a) in mdl.sized:
                sv, ev = mdl.sized[i, a]
                m.add_hint(sv, int(siz[i, a]))
                m.add_hint(ev, int(hi[i, a]))
    for (i, a), d in mdl.areas.items():
        m.add_hint(d, int(np.prod(np.delete(siz[i], a))))
    for a in range(dim):
        m.add_hint(mdl.ext[a], int(e[a]))
    for p, a, b in mdl.products:
        m.add_hint(p, int(e[a] * e[b]))
    if mdl.volume is not None:
        m.add_hint(mdl.volume, math.prod(int(v) for v in e))
    for i, f in mdl.floor.items():
        m.add_hint(f, int(lo[i, g] == 0))
    for (i, j), s in mdl.rests.items():
        c2 = 2 * lo[i, :g] + siz[i, :g]
        on = hi[j, g] == lo[i, g] and np.all(2 * lo[j, :g] <= c2) and np.all(c2 <= 2 * hi[j, :g])
        m.add_hint(s, int(bool(on)))
    for (u, v, a), b in mdl.sep.items():
        m.add_hint(b, int(hi[u, a] <= lo[v, a]))


def _read(mdl: _Model, solver: cp_model.CpSolver) -> tuple[np.ndarray, np.ndarray]:
    n = len(mdl.pos)
    pos = np.array([[solver.value(v) for v in mdl.pos[i]] for i in range(n)], dtype=np.int64)
    siz = np.array([[solver.value(mdl.size_expr(i, a)) for a in range(mdl.dim)] for i in range(n)], dtype=np.int64)
    return pos, siz



def solve_cpsat(
    items: np.ndarray,
    dim: int,
    *,
    time_limit: float = DEFAULT_TIME_LIMIT,
    workers: int | None = None,
    support: bool = True,
    hint: tuple[np.ndarray, np.ndarray] | None = None,
    upper_bound: float | None = None,
    seed: int = 0,
) -> SolveResult:
    """Pack ``items`` with CP-SAT within ``time_limit`` seconds (wall clock, model building included).

    :param items: item dimensions, shape ``(N, dim)``.
    :param dim: 2 or 3.
    :param time_limit: seconds for everything (the heuristic bound, building, search).
    :param workers: CP-SAT search workers; ``None`` for ``os.cpu_count()``.
    :param support: enforce centre-of-gravity support.
    :param hint: a feasible packing ``(positions, sizes)``, each ``(N, dim)``: given to CP-SAT as a
        complete solution hint, and its cost bounds the objective, so the result is never worse.
        Without a hint, the Lego heuristic's packing supplies that bound (and in 3D it is the optimisation
        model's hint when the bin enumeration found nothing).
    :param upper_bound: only look for packings of cost at most this; if there is none, CP-SAT proves
        the model infeasible and the hint/fallback is returned.
    :param seed: CP-SAT random seed.
    :return: the best packing found. ``extra``: ``optimal`` (proved), ``status`` (CP-SAT's), ``objective``
        (cost of the packing CP-SAT found, ``None`` when it found none), ``bound`` (the proved lower bound on
        the cost of every packing, kept whether or not a packing was found; see the module docstring),
        ``feasible`` (False only for the fallback packing, which
        a benchmark must score 0), ``source`` (``"cpsat"``, ``"hint"`` or ``"lego-fallback"``), ``phase``
        (``"fixed-bin"``: the packing came from a fixed-bin model, ``"optimisation"``: from the optimisation
        model), ``workers``, ``time_limit``, ``solver_seconds`` (CP-SAT's wall time over all its solves).
    :raises ValueError: a bad ``dim``, item array, time limit, worker count or hint.
    """
    t0 = time.perf_counter()
    items = np.asarray(items, dtype=np.int64)
    if dim not in (2, 3) or items.ndim != 2 or items.shape[1] != dim or len(items) == 0:
        raise ValueError(f"items must have shape (N, {dim}) with N >= 1 and dim 2 or 3, got {items.shape} and dim {dim!r}")
    if (items <= 0).any():
        raise ValueError("item sizes must be positive")
    check_item_sides(items)
    workers = int(workers) if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    time_limit = float(time_limit)
    if not time_limit > 0:
        raise ValueError(f"time_limit must be positive, got {time_limit}")

    fallback: tuple[np.ndarray, np.ndarray]
    if hint is not None:
        hp, hs = (np.asarray(h, dtype=np.int64) for h in hint)
        errors = check_packing(items, hp, hs, support=support)
        if errors:
            raise ValueError(f"the hint is not a feasible packing: {errors[0]}")
        fallback = (hp, hs)
    else:
        r = lego.solve(items, dim, SolveOptions(support=support))
        fallback = (np.asarray(r.positions, dtype=np.int64), np.asarray(r.sizes, dtype=np.int64))
    # Every cost is an integer, so a fractional bound rounds down.
    ub_cost = int(round(packing_cost(*fallback)))
    if upper_bound is not None:
        ub_cost = min(ub_cost, math.floor(upper_bound + 1e-9))

    extra: dict[str, Any] = {"workers": workers, "time_limit": time_limit}
    solver_seconds = 0.0

    def _solver(seconds: float) -> cp_model.CpSolver:
        solver = cp_model.CpSolver()
        prm = solver.parameters
        prm.num_workers = workers
        prm.random_seed = int(seed)
        prm.max_time_in_seconds = max(0.05, seconds)
        # CP-SAT's own Ctrl-C handler would end the search early and swallow the signal: the run would go on,
        # keeping a packing an uninterrupted run would not give. Python then raises it once the search returns.
        prm.catch_sigint_signal = False
        return solver

    # 3D: bin enumeration, a fixed-bin feasibility model per candidate bin (see the module docstring).
    lb_cost = 0
    best: tuple[np.ndarray, np.ndarray] | None = None  # the cheapest packing a fixed-bin model found
    if dim == 3:
        best_cost = int(round(packing_cost(*fallback)))
        limit = min(ub_cost, best_cost - 1)
        bins = _bins(items, support, limit)
        proved: set[tuple[int, ...]] = set()  # bins proved unable to hold the items
        tried: set[tuple[int, ...]] = set()
        n = len(items)

        def attempt(ext: tuple[int, ...], seconds: float) -> bool:
            nonlocal best, best_cost, solver_seconds
            tried.add(ext)
            fx = _build_fixed(items, ext, support)
            if fx is None:
                proved.add(ext)
                return False
            solver = _solver(seconds)
            status = solver.solve(fx.model)
            solver_seconds += float(solver.wall_time)
            if status == cp_model.MODEL_INVALID:
                raise RuntimeError(f"CP-SAT rejected the fixed-bin model: {fx.model.validate()}")
            if status == cp_model.INFEASIBLE:
                proved.add(ext)
            if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
                return False
            pos = np.array([[solver.value(v) for v in fx.pos[i]] for i in range(n)], dtype=np.int64)
            siz = np.array([[solver.value(v) for v in fx.size[i]] for i in range(n)], dtype=np.int64)
            best, best_cost = (pos, siz), int(round(packing_cost(pos, siz)))
            return True

        def run_until(deadline: float, todo: list[tuple[int, ...]], per_bin: float, stop: bool) -> None:
            for k, ext in enumerate(todo):
                left = deadline - time.perf_counter()
                if left <= 0.05:
                    return
                if ext in tried or bin_cost(np.array(ext)) >= best_cost:
                    continue
                if attempt(ext, min(per_bin, left / (len(todo) - k) if stop else per_bin, left)) and stop:
                    return

        if bins:
            vol = total_volume(items)
            # 0. a packing in hand first, in a bin with 60 % spare volume (skipped when the hint is cheaper):
            #    at 30-50 items neither near-full bins nor the optimisation model find one in a few seconds,
            #    while such a roomy bin takes 0.1-2.5 s, so short (equal-time) limits still get a result
            for slack in ROOMY_SLACKS:
                run_until(t0 + ROOMY_SHARE * time_limit, [e for c, v, e in bins if v >= slack * vol][:1], time_limit, True)
                if best is not None:
                    break
            # 1. the least-cost bins: a packing there is optimal
            least = bins[0][0]
            until = min(time.perf_counter() + FIXED_BIN_SHARE * time_limit, t0 + LADDER_END * time_limit)
            run_until(until, [e for c, _, e in bins if c == least], time_limit, True)
            # 2. a bin with little spare volume for a good packing, then ever cheaper bins, each for a short time
            for slack in (1.1, 1.3, 1.6, 2.0):
                before = best_cost
                start = [e for c, v, e in bins if v >= slack * vol and e not in tried][:1]
                run_until(t0 + LADDER_END * time_limit, start, LADDER_START * time_limit, True)
                if best_cost < before:
                    break
            if best is not None:
                # roomiest first: of equal cost the most cube-like, and mostly the dearest first
                down = [e for c, v, e in sorted(bins, key=lambda t: (-t[1], t[0], t[2])) if c < best_cost]
                run_until(t0 + LADDER_END * time_limit, down, LADDER_STEP * time_limit, False)
            # every bin cheaper than the best packing not proved infeasible bounds the optimum from below; with all
            # of them refuted, so is every bin up to the enumeration's limit (an upper_bound below the fallback's cost
            # leaves the bins between the two untried)
            unproved = [c for c, _, e in bins if e not in proved and c < best_cost]
            lb_cost = min(unproved, default=min(best_cost, limit + 1))
        if best is not None:
            ub_cost = min(ub_cost, best_cost)
            if lb_cost >= best_cost:
                extra.update(
                    optimal=True,
                    status="OPTIMAL",
                    objective=packing_cost(*best),
                    bound=float(best_cost),
                    feasible=True,
                    source="cpsat",
                    phase="fixed-bin",
                    solver_seconds=solver_seconds,
                )
                return SolveResult(best[0], best[1], extra)

    # Then the optimisation model, with the rest of the time and the best packing known as its hint.
    mdl = _build(items, support, ub_cost, lb_cost=lb_cost)
    if best is not None:
        _hint(mdl, *best)
    elif packing_cost(*fallback) <= ub_cost and (hint is not None or dim == 3):
        _hint(mdl, *fallback)
    solver = _solver(time_limit - (time.perf_counter() - t0))
    status = solver.solve(mdl.model)
    if status == cp_model.MODEL_INVALID:  # a bug in the model, never an answer about the instance
        raise RuntimeError(f"CP-SAT rejected the model: {mdl.model.validate()}")
    found = status in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    # The model holds the packings of cost at most ub_cost, so its bound holds for every packing up to ub_cost + 1;
    # it is 0 when CP-SAT stopped early, hence the bounds proved before the search.
    model_bound = ub_cost + 1 if status == cp_model.INFEASIBLE else math.ceil(solver.best_objective_bound - 1e-9)
    bound = float(max(cost_lower_bound(items), lb_cost, min(model_bound, ub_cost + 1)))
    extra.update(optimal=status == cp_model.OPTIMAL, status=solver.status_name(status), phase="optimisation")
    if found:
        pos, siz = _read(mdl, solver)
        extra.update(objective=packing_cost(pos, siz), feasible=True, source="cpsat")
        if best is not None and packing_cost(*best) < extra["objective"]:  # never worse than a fixed-bin packing
            pos, siz = best
            extra.update(objective=packing_cost(pos, siz), phase="fixed-bin")
    elif best is not None:  # the optimisation model ran out of time before reading its hint back
        pos, siz = best
        extra.update(status="FEASIBLE", objective=packing_cost(pos, siz), phase="fixed-bin", feasible=True, source="cpsat")
    else:  # no packing found: the bound stays, the packing is the hint or the flagged fallback
        pos, siz = fallback
        source = "hint" if hint is not None else "lego-fallback"
        extra.update(objective=None, feasible=hint is not None, source=source)
    if extra["objective"] is not None:  # a packing that meets the bound is optimal, whatever CP-SAT's status
        extra["optimal"] = bool(extra["optimal"] or bound >= extra["objective"])
    extra["bound"] = bound
    extra["solver_seconds"] = solver_seconds + float(solver.wall_time)
    return SolveResult(pos, siz, extra)


def solve(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """Registry entry ``cpsat``: reads ``time_limit`` (default 10 s), ``workers``, ``support`` and ``seed``."""
    return solve_cpsat(
        items,
        dim,
        time_limit=opts.time_limit if opts.time_limit is not None else DEFAULT_TIME_LIMIT,
        workers=opts.workers,
        support=opts.support,
        seed=opts.seed,
    )

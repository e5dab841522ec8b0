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

Measured with ``benchmarks/bench_cpsat.py`` (2 workers, generated instances of side 10, with support):
2D is proved optimal in well under a second up to 30 items and in about 4 s at 50; 3D in about 0.5 s at
10 items, while at 20 items the search usually stalls at a bin of cost 314 (reward 0.955) in 30 s.

If CP-SAT finds no packing in time, the result is the hint when one was given (``extra["feasible"]``
True, ``extra["source"] == "hint"``); otherwise it is the Lego heuristic's packing with
``extra["feasible"]`` **False**: a complete, checkable packing, but *not* a solver result. The paper
scores a solver that found nothing as reward 0, and so should every benchmark that reads this result.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ortools.sat.python import cp_model

from sb3_r2.baselines import SolveOptions, SolveResult
from sb3_r2.envs.geometry import bin_cost, check_packing, orientations

__all__ = ["DEFAULT_TIME_LIMIT", "cost_lower_bound", "solve", "solve_cpsat"]

DEFAULT_TIME_LIMIT = 10.0


def _feasible_extents(items: np.ndarray, ub_cost: float | None = None) -> tuple[int, int, int]:
    """Least cost, and least and greatest single extent, over integer bins that could hold the items.

    A bin qualifies when each extent is at least the largest smallest side of an item, its area/volume
    is at least the items' total, and its cost is at most ``ub_cost`` (default: the cost of the least
    qualifying square/cube, so the least cost is always among those enumerated). The cost is symmetric
    in the extents, so one range serves every axis.

    :return: ``(least cost, least extent, greatest extent)``; when no bin qualifies, the least cost
        exceeds ``ub_cost``.
    """
    items = np.asarray(items, dtype=np.int64)
    dim = items.shape[1]
    vol = int(np.prod(items, axis=1).sum())
    lo = int(items.min(axis=1).max())
    if ub_cost is None:
        side = max(lo, math.isqrt(vol) if dim == 2 else round(vol ** (1 / 3)))
        while side**dim < vol:
            side += 1
        ub_cost = 2 * side if dim == 2 else 3 * side * side
    ub = math.floor(ub_cost + 1e-9)
    # an extent beyond hi costs more than ub even with the others at their least
    hi = max(lo, ub - lo if dim == 2 else (ub - lo * lo) // (2 * lo))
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


def _build(items: np.ndarray, support: bool, ub_cost: int, *, symmetry: bool = True, redundant: bool = True) -> _Model:
    items = np.asarray(items, dtype=np.int64)
    n, dim = items.shape
    g = dim - 1
    m = cp_model.CpModel()
    lb_cost, e_lo, e_hi = _feasible_extents(items, ub_cost)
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
            m.add(area >= int(np.prod(items, axis=1).sum()))
            mdl.volume = area
    else:
        for a, b in ((0, 1), (1, 2), (0, 2)):
            p = m.new_int_var(int(lb_e[a] * lb_e[b]), ub_e[a] * ub_e[b], f"E{a}E{b}")
            m.add_multiplication_equality(p, [ext[a], ext[b]])
            mdl.products.append((p, a, b))
        cost = sum(p for p, _, _ in mdl.products)
        if redundant:
            vol = m.new_int_var(int(np.prod(lb_e)), int(np.prod(ub_e)), "vol")
            m.add_multiplication_equality(vol, [mdl.products[0][0], ext[2]])
            m.add(vol >= int(np.prod(items, axis=1).sum()))
            mdl.volume = vol
    m.add(cost <= ub_cost)
    m.add(cost >= lb_cost)
    m.minimize(cost)

    # No overlap.
    if dim == 2:
        m.add_no_overlap_2d([ivl[i][0] for i in range(n)], [ivl[i][1] for i in range(n)])
    else:
        for i in range(n):
            for j in range(i + 1, n):
                lits = []
                for a in range(3):
                    # two items too long to sit side by side along an axis in any bin within the bounds
                    if int(items[i].min() + items[j].min()) > ub_e[a]:
                        continue
                    pair = []
                    for u, v in ((i, j), (j, i)):
                        b = m.new_bool_var(f"sep{u}_{v}_{a}")
                        m.add(pos[u][a] + size[u][a] <= pos[v][a]).only_enforce_if(b)
                        mdl.sep[u, v, a] = b
                        pair.append(b)
                    m.add_at_most_one(pair)
                    lits += pair
                m.add_bool_or(lits)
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

    # Centre-of-gravity support.
    if support:
        for i in range(n):
            f = m.new_bool_var(f"floor{i}")
            m.add(pos[i][g] == 0).only_enforce_if(f)
            m.add(pos[i][g] >= 1).only_enforce_if(~f)
            mdl.floor[i] = f
            lits = [f]
            for j in range(n):
                if j == i or int(items[i].min() + items[j].min()) > ub_e[g]:
                    continue  # cannot be stacked in any bin within the bounds
                s = m.new_bool_var(f"on{i}_{j}")
                m.add(pos[i][g] == pos[j][g] + size[j][g]).only_enforce_if(s)
                for a in range(g):
                    c2 = 2 * pos[i][a] + size[i][a]
                    m.add(2 * pos[j][a] <= c2).only_enforce_if(s)
                    m.add(c2 <= 2 * pos[j][a] + 2 * size[j][a]).only_enforce_if(s)
                if dim == 3:
                    # resting on j: above it, and overlapping it horizontally (the centre is over j)
                    m.add_implication(s, mdl.sep[j, i, g])
                    for a in range(g):
                        for key in ((i, j, a), (j, i, a)):
                            if key in mdl.sep:
                                m.add_implication(s, ~mdl.sep[key])
                mdl.rests[i, j] = s
                lits.append(s)
            m.add_bool_or(lits)

    if symmetry:
        k = int(np.argmax(np.prod(items, axis=1)))
        mdl.anchor = k
        for a in range(g):
            m.add(2 * pos[k][a] + size[k][a] <= ext[a])
        if dim == 3:
            m.add(ext[0] >= ext[1])
    return mdl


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
        m.add_hint(mdl.volume, int(np.prod(e)))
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


def _cost(positions: np.ndarray, sizes: np.ndarray) -> float:
    return float(bin_cost((np.asarray(positions) + np.asarray(sizes)).max(axis=0)))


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
        Without a hint, the Lego heuristic's packing only supplies that bound (it is not hinted).
    :param upper_bound: only look for packings of cost at most this; if there is none, CP-SAT proves
        the model infeasible and the hint/fallback is returned.
    :param seed: CP-SAT random seed.
    :return: the best packing found. ``extra``: ``optimal`` (proved), ``status`` (CP-SAT's), ``objective``
        (cost of the packing CP-SAT found, ``None`` when it found none), ``bound`` (CP-SAT's proved lower
        bound on the cost, ``None`` when unknown), ``feasible`` (False only for the fallback packing, which
        a benchmark must score 0), ``source`` (``"cpsat"``, ``"hint"`` or ``"lego-fallback"``), ``workers``,
        ``time_limit``.
    :raises ValueError: a bad ``dim``, item array, time limit, worker count or hint.
    """
    t0 = time.perf_counter()
    items = np.asarray(items, dtype=np.int64)
    if dim not in (2, 3) or items.ndim != 2 or items.shape[1] != dim or len(items) == 0:
        raise ValueError(f"items must have shape (N, {dim}) with N >= 1 and dim 2 or 3, got {items.shape} and dim {dim!r}")
    if (items <= 0).any():
        raise ValueError("item sizes must be positive")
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
        from sb3_r2.baselines import lego

        r = lego.solve(items, dim, SolveOptions(support=support))
        fallback = (np.asarray(r.positions, dtype=np.int64), np.asarray(r.sizes, dtype=np.int64))
    # Every cost is an integer, so a fractional bound rounds down.
    ub_cost = int(round(_cost(*fallback)))
    if upper_bound is not None:
        ub_cost = min(ub_cost, math.floor(upper_bound + 1e-9))

    mdl = _build(items, support, ub_cost)
    if hint is not None and _cost(*fallback) <= ub_cost:
        _hint(mdl, *fallback)
    solver = cp_model.CpSolver()
    prm = solver.parameters
    prm.num_workers = workers
    prm.random_seed = int(seed)
    prm.max_time_in_seconds = max(0.05, time_limit - (time.perf_counter() - t0))
    status = solver.solve(mdl.model)
    if status == cp_model.MODEL_INVALID:  # a bug in the model, never an answer about the instance
        raise RuntimeError(f"CP-SAT rejected the model: {mdl.model.validate()}")
    found = status in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    extra: dict[str, Any] = {
        "optimal": status == cp_model.OPTIMAL,
        "status": solver.status_name(status),
        "workers": workers,
        "time_limit": time_limit,
    }
    if found:
        pos, siz = _read(mdl, solver)
        extra.update(objective=_cost(pos, siz), bound=float(solver.best_objective_bound), feasible=True, source="cpsat")
    else:
        pos, siz = fallback
        source = "hint" if hint is not None else "lego-fallback"
        extra.update(objective=None, bound=None, feasible=hint is not None, source=source)
        if status == cp_model.INFEASIBLE:
            extra["bound"] = float(ub_cost + 1)
    extra["solver_seconds"] = float(solver.wall_time)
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

"""``--method ep`` and ``--method ep-cpsat``: extreme-point placement with gravity, multi-start and beam search.

Extreme points (Crainic, Perboli and Tadei 2008, "Extreme point-based heuristics for three-dimensional
bin packing"), adapted to an open bin whose cost ``C`` is minimised and to gravity along the last axis:

- *Extreme points.* Placing an item with corner ``p`` and size ``s`` adds, for each axis ``a``, the
  corner ``p + s_a e_a`` projected along every other axis ``b`` (towards 0) onto the nearest face of a
  placed item, or onto the wall ``0``: 6 points in 3D, 2 in 2D. Points inside an item are dropped.
- *Gravity.* An item put at a point falls along the last axis onto the highest top below it (or the
  floor). The move is legal if it overlaps nothing and, with support, the item's centre of gravity lies
  in the closed footprint of an item whose top is the item's bottom. Nothing else is needed: a legal
  move may slide under an overhang, as the feasibility check allows.
- *Choice.* Items are placed in a given order; each goes where (orientation, point) the cost of the
  minimal bin grows least, ties broken by lower bottom, then lower top, then lower coordinates from the
  next-to-last axis down, then orientation index (see :func:`_keys`).
- *Multi-start.* ``opts.starts`` orders: start 0 sorts by decreasing volume, start 1 by decreasing
  longest side, start 2 by decreasing footprint-to-be (product of the two longest sides), the rest are
  random: decreasing volume scaled by log-normal noise (sigma 0.5) drawn from ``opts.seed``. Big items
  still tend to come first; uniform shuffles, tried too, gave clearly worse packings.
- *Beam.* ``opts.beam = K`` keeps the ``K`` cheapest distinct partial packings after every item (by bin
  cost, then the same tie-breaks); ``K = 1`` is exactly the greedy (tested). The greedy's own partial
  packing always stays in the beam (in place of the ``K``-th), so a beam is never worse than the greedy
  of the same order; without that, beams of 2 to 16 lost to it in about 1 run in 10.
- *Lego floor.* The Lego packing of :mod:`sb3_r2.baselines.lego` is one more candidate (``extra["lego"]``,
  default on up to :data:`LEGO_FLOOR_MAX_ITEMS` items), so ``ep`` is never worse than Lego on those instances by
  construction. Lego's moves are the env's full candidate set, about ``n^3.5`` in the items (250 items: 12 CPU s), so
  on larger instances without a time limit the floor would never end; it is left out there
  (``extra["lego_skipped"]``) unless ``extra["lego"]`` is True.

``opts.time_limit`` (default: none) is checked between starts and between items; the starts stop at
``1 - LEGO_SHARE`` of it, so that the Lego floor has the rest (within a time limit the floor is dropped
if it does not finish in time). When the time runs out during the first start, the items not yet placed
go on the floor in a row beyond the bin (``extra["timed_out"]``), so even a huge instance ends on time
with a feasible packing. Progress on stderr counts the items of each start and of the Lego floor when
``opts.extra["progress"]`` is true (a bar), and by default a bar on a terminal for :data:`PROGRESS_MIN_ITEMS` items
or more, and elsewhere, whatever the size, a line every :data:`~sb3_r2.common.progress.PROGRESS_EVERY_S` seconds
(a solve shorter than that prints nothing). Move generation and the
point update are numba kernels (cached on disk, like the env's), which made beam search about 7x faster than the
numpy version it replaced; from :data:`GRID_MIN_PLACED` placed items, a move is checked only against the items near
its footprint (a grid over the floor), with the same moves.

``ep-cpsat`` hands the ``ep`` packing to CP-SAT as a hint and an upper bound.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np

from sb3_r2.baselines import SolveOptions, SolveResult
from sb3_r2.baselines.ep_grid import grid_moves_kernel
from sb3_r2.baselines.lego import PROGRESS_MIN_ITEMS, lego_pack
from sb3_r2.common.progress import item_progress, show_progress
from sb3_r2.envs.geometry import bin_cost, check_item_sides, orientations, packing_cost

__all__ = [
    "DEFAULT_CPSAT_TIME_LIMIT",
    "LEGO_FLOOR_MAX_ITEMS",
    "PROGRESS_MIN_ITEMS",
    "ep_pack",
    "item_orders",
    "solve",
    "solve_ep_cpsat",
]

DEFAULT_CPSAT_TIME_LIMIT = 10.0
#: share of ``opts.time_limit`` kept for the Lego floor
LEGO_SHARE = 0.1
#: without a time limit, instances of more items than this get no Lego floor unless ``extra["lego"]`` asks for it
LEGO_FLOOR_MAX_ITEMS = 300


@dataclass(frozen=True)
class _Partial:
    """A partial packing of the first ``t`` items of an order (arrays are never written after creation)."""

    lo: np.ndarray  # (t, d) corners, row k for the k-th item of the order
    hi: np.ndarray  # (t, d) lo + rotated size
    ext: np.ndarray  # (d,) extents of the minimal bin
    eps: np.ndarray  # (E, d) extreme points


@nb.njit(cache=True, nogil=True)
def _moves_kernel(lo, hi, eps, orient, support):  # pragma: no cover - compiled
    p, d = lo.shape
    g = d - 1
    e_n, r_n = eps.shape[0], orient.shape[0]
    out_pos = np.empty((e_n * r_n, d), np.int64)
    out_o = np.empty(e_n * r_n, np.int64)
    foot = np.empty(p, np.bool_)
    m = 0
    for e in range(e_n):
        for r in range(r_n):
            # fall from the point onto the highest top below it (footprints overlap on open intervals)
            z = 0
            for j in range(p):
                f = True
                for a in range(g):
                    if not (lo[j, a] < eps[e, a] + orient[r, a] and eps[e, a] < hi[j, a]):
                        f = False
                        break
                foot[j] = f
                if f and hi[j, g] <= eps[e, g] and hi[j, g] > z:
                    z = hi[j, g]
            ok = True
            for j in range(p):
                if foot[j] and lo[j, g] < z + orient[r, g] and hi[j, g] > z:
                    ok = False
                    break
            if ok and support and z > 0:
                ok = False
                for j in range(p):
                    if hi[j, g] == z:
                        inside = True
                        for a in range(g):
                            c2 = 2 * eps[e, a] + orient[r, a]
                            if c2 < 2 * lo[j, a] or c2 > 2 * hi[j, a]:
                                inside = False
                                break
                        if inside:
                            ok = True
                            break
            if ok:
                for a in range(g):
                    out_pos[m, a] = eps[e, a]
                out_pos[m, g] = z
                out_o[m] = r
                m += 1
    return out_pos[:m], out_o[:m]


#: placed items from which :func:`_moves` finds the items near a move through a grid over the floor
#: (:mod:`sb3_r2.baselines.ep_grid`): below, the plain kernel's scan of every item is as fast
GRID_MIN_PLACED = 64


@nb.njit(cache=True, nogil=True)
def _points_kernel(lo, hi, eps):  # pragma: no cover - compiled
    """Extreme points after the item in the last row of ``lo``/``hi`` was placed."""
    p, d = lo.shape
    new = np.empty((d * (d - 1), d), np.int64)
    out = np.empty((eps.shape[0] + d * (d - 1), d), np.int64)
    out[: eps.shape[0]] = eps
    m = _add_points(lo, hi, p, out, eps.shape[0], new)
    return out[:m].copy()


@nb.njit(cache=True, nogil=True)
def _add_points(lo, hi, p, eps, n_e, new):  # pragma: no cover - compiled
    """:func:`_points_kernel` in place (the roll-out kernel's form): update the ``n_e`` points in the buffer
    ``eps`` after the item in row ``p - 1`` was placed (rows ``0..p-1`` of ``lo``/``hi`` are the packing); return the
    new count. ``new`` is scratch of shape ``(d (d - 1), d)``. Same points in the same order as the kernel, so that the
    moves come in the same order and ties go the same way."""
    d = lo.shape[1]
    k = p - 1
    n_new = 0
    for a in range(d):
        for b in range(d):
            if b == a:
                continue
            for c in range(d):
                new[n_new, c] = lo[k, c]
            new[n_new, a] = hi[k, a]
            land = 0
            for j in range(p):
                if hi[j, b] <= new[n_new, b] and hi[j, b] > land:
                    hit = True
                    for c in range(d):
                        if c != b and not (lo[j, c] <= new[n_new, c] and new[n_new, c] < hi[j, c]):
                            hit = False
                            break
                    if hit:
                        land = hi[j, b]
            new[n_new, b] = land
            n_new += 1
    m = 0
    for i in range(n_e):  # compacting forwards: row m <= i is free
        if not _inside(lo, hi, k, eps[i]):
            for c in range(d):
                eps[m, c] = eps[i, c]
            m += 1
    for i in range(n_new):
        dead = False
        for j in range(p):
            if _inside(lo, hi, j, new[i]):
                dead = True
                break
        for q in range(m):
            if dead:
                break
            same = True
            for c in range(d):
                if eps[q, c] != new[i, c]:
                    same = False
                    break
            dead = same
        if not dead:
            for c in range(d):
                eps[m, c] = new[i, c]
            m += 1
    return m



@nb.njit(cache=True, nogil=True, inline="always")
def _inside(lo, hi, j, point):  # pragma: no cover - compiled
    for c in range(lo.shape[1]):
        if not (lo[j, c] <= point[c] and point[c] < hi[j, c]):
            return False
    return True


def _moves(state: _Partial, orient: np.ndarray, support: bool) -> tuple[np.ndarray, np.ndarray]:
    """Legal moves of one item at the state's extreme points, all orientations at once.

    :param orient: the item's distinct rotations, shape ``(R, d)``.
    :return: ``(positions, orientation_index)`` of the legal moves, shapes ``(M, d)`` and ``(M,)``,
        in (point, orientation) order.
    """
    kernel = grid_moves_kernel if len(state.lo) >= GRID_MIN_PLACED else _moves_kernel
    return kernel(state.lo, state.hi, state.eps, orient, support)


def _keys(pos: np.ndarray, size: np.ndarray, ext: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sort keys of moves, most significant first: bin cost after the move, bottom, top, then the other
    coordinates from the next-to-last axis down (lower first)."""
    g = pos.shape[1] - 1
    new_ext = np.maximum(ext[None, :], pos + size)
    keys = [bin_cost(new_ext), pos[:, g], pos[:, g] + size[:, g]]
    keys += [pos[:, a] for a in range(g - 1, -1, -1)]
    return tuple(keys)


def _child(state: _Partial, p: np.ndarray, s: np.ndarray) -> _Partial:
    lo = np.vstack([state.lo, p[None, :]])
    hi = np.vstack([state.hi, (p + s)[None, :]])
    return _Partial(lo, hi, np.maximum(state.ext, p + s), _points_kernel(lo, hi, state.eps))


def ep_pack(
    items: np.ndarray,
    order: np.ndarray,
    *,
    beam: int = 1,
    support: bool = True,
    deadline: float | None = None,
    complete: bool = False,
    progress: Callable[[int], None] | None = None,
    on_cut: Callable[[], None] | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Pack ``items`` in ``order`` by extreme points; beam search of width ``beam`` (1: the greedy).

    :param items: item dimensions, shape ``(N, d)``, gravity along the last axis.
    :param order: a permutation of ``range(N)``: the placement order.
    :param beam: partial packings kept after each item.
    :param support: enforce centre-of-gravity support.
    :param deadline: a ``time.perf_counter()`` value; past it, give up and return ``None``.
    :param complete: past the deadline, put the remaining items on the floor in a row beyond the greedy's
        partial packing (feasible, with support too) and return that instead of ``None``.
    :param progress: called with the number of items placed so far, after every item.
    :param on_cut: called when ``complete`` had to put items in the row.
    :return: ``(positions, sizes)`` of the best complete packing, shapes ``(N, d)``, row ``i`` for item ``i``.
    """
    items = np.asarray(items, dtype=np.int64)
    n, d = items.shape
    rots: dict[int, np.ndarray] = {}  # built when the item comes: a million items would take seconds up front
    start = _Partial(np.zeros((0, d), np.int64), np.zeros((0, d), np.int64), np.zeros(d, np.int64), np.zeros((1, d), np.int64))
    states = [start]
    greedy = 0  # index in states of the greedy's partial packing
    for t, i in enumerate(order):
        if deadline is not None and time.perf_counter() > deadline:
            if not complete:
                return None
            if on_cut is not None:
                on_cut()
            return _row_after(states[greedy], items, order, t)
        if progress is not None:
            progress(t)
        orient = rots.get(i)
        if orient is None:
            orient = rots[i] = orientations(items[i])
        cand_parent, cand_pos, cand_o, cand_keys = [], [], [], []
        for b, st in enumerate(states):
            pos, o_idx = _moves(st, orient, support)
            if len(pos) == 0:
                # cannot happen (a point beyond every item on the floor is always legal), but stay total
                pos = np.zeros((1, d), np.int64)
                pos[0, 0] = st.ext[0]
                o_idx = np.zeros(1, np.int64)
            cand_parent.append(np.full(len(pos), b))
            cand_pos.append(pos)
            cand_o.append(o_idx)
            cand_keys.append(_keys(pos, orient[o_idx], st.ext))
        parent = np.concatenate(cand_parent)
        pos = np.concatenate(cand_pos)
        o_idx = np.concatenate(cand_o)
        keys = [np.concatenate([k[j] for k in cand_keys]) for j in range(len(cand_keys[0]))]
        # lexsort: last key is primary; orientation, then parent rank break the remaining ties
        rank = np.lexsort([parent, o_idx, *keys[::-1]])
        # the greedy's move: the first-ranked move of the state on the greedy's trajectory
        g_j = int(rank[np.argmax(parent[rank] == greedy)])
        chosen: list[int] = []
        seen: set[tuple] = set()
        for j in rank:
            # beam states are distinct and children of distinct parents differ, so only moves of one
            # parent that land on the same placement (from different points) can repeat
            sig = (int(parent[j]), int(o_idx[j]), *pos[j].tolist())
            if sig in seen:
                continue
            seen.add(sig)
            chosen.append(int(j))
            if len(chosen) == beam:
                break
        if g_j not in chosen:
            # keep the greedy's trajectory alive, so a beam is never worse than the greedy
            chosen[-1] = g_j
        greedy = chosen.index(g_j)
        nxt = [_child(states[parent[j]], pos[j], orient[o_idx[j]]) for j in chosen]
        states = nxt
    if progress is not None:
        progress(n)
    best = min(states, key=lambda st: float(bin_cost(st.ext)))
    pos = np.empty((n, d), np.int64)
    size = np.empty((n, d), np.int64)
    pos[order] = best.lo
    size[order] = best.hi - best.lo
    return pos, size


def _row_after(state: _Partial, items: np.ndarray, order: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """The partial packing of the first ``t`` items of ``order``, the others lying on the floor side by side
    beyond it along the first axis, each on its largest face (longest side first): no overlap, no support
    needed."""
    n, d = items.shape
    pos = np.zeros((n, d), np.int64)
    size = np.empty((n, d), np.int64)
    pos[order[:t]] = state.lo
    size[order[:t]] = state.hi - state.lo
    rest = order[t:]
    size[rest] = -np.sort(-items[rest], axis=1)  # shortest side vertical
    pos[rest, 0] = int(state.ext[0]) + np.concatenate([[0], np.cumsum(size[rest[:-1], 0])])
    return pos, size


def item_orders(items: np.ndarray, starts: int, seed: int) -> list[np.ndarray]:
    """Placement orders of the multi-start: three deterministic ones, then noisy decreasing volume.

    :param items: item dimensions, shape ``(N, d)``.
    :param starts: number of orders returned.
    :param seed: seed of the noisy orders.
    """
    items = np.asarray(items, dtype=np.int64)
    vol = np.prod(items, axis=1).astype(np.float64)
    srt = -np.sort(-items, axis=1)
    idx = np.arange(len(items))
    orders = [
        np.lexsort((idx, -srt[:, 0], -vol)),
        np.lexsort((idx, -vol, -srt[:, 0])),
        np.lexsort((idx, -vol, -srt[:, 0] * srt[:, 1])),
    ]
    rng = np.random.default_rng(seed)
    while len(orders) < starts:
        orders.append(np.argsort(-vol * rng.lognormal(0.0, 0.5, len(items)), kind="stable"))
    return orders[:starts]



def solve(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """Best of ``opts.starts`` extreme-point packings (beam ``opts.beam``) and the Lego packing.

    :param items: item dimensions, shape ``(N, dim)``.
    :param dim: 2 or 3 (the last axis is vertical in both).
    :param opts: ``starts``, ``beam``, ``seed``, ``support``, ``time_limit`` (default: none) are read;
        ``extra["lego"]`` False leaves the Lego candidate out and True keeps it at any size (default: kept within
        a time limit, and without one up to :data:`LEGO_FLOOR_MAX_ITEMS` items), ``extra["progress"]`` True/False
        shows or hides the progress bar (default: a bar on a terminal from :data:`PROGRESS_MIN_ITEMS` items, and
        elsewhere a line every :data:`~sb3_r2.common.progress.PROGRESS_EVERY_S` seconds).
    :return: the packing; ``extra`` holds ``start`` (index of the winning order, ``-1`` for Lego),
        ``starts_run``, when the time limit cut the first start short ``timed_out``, and ``lego_skipped`` when the
        size left the Lego floor out.
    :raises ValueError: a bad item array, or a side above ``MAX_ITEM_SIDE``.
    """
    t0 = time.perf_counter()
    items = np.asarray(items, dtype=np.int64)
    if items.ndim != 2 or items.shape[1] != dim:
        raise ValueError(f"expected items of shape (N, {dim}), got {items.shape}")
    check_item_sides(items)
    deadline = None if opts.time_limit is None else t0 + float(opts.time_limit)
    starts_deadline = None if deadline is None else t0 + (1.0 - LEGO_SHARE) * float(opts.time_limit)
    best: tuple[float, int, np.ndarray, np.ndarray] | None = None
    runs = 0
    cut: list[bool] = []
    show = opts.extra.get("progress")
    bar = None
    if show_progress(show, len(items), PROGRESS_MIN_ITEMS):
        bar = item_progress(len(items), "ep", "item", show=show)
    try:
        for k, order in enumerate(item_orders(items, max(1, opts.starts), opts.seed)):
            if bar is not None:
                bar.reset(total=len(items))
                bar.set_description(f"ep start {k + 1}/{max(1, opts.starts)}")
            packed = ep_pack(
                items,
                order,
                beam=max(1, opts.beam),
                support=opts.support,
                deadline=starts_deadline,
                complete=k == 0,
                progress=None if bar is None else lambda t: bar.update(t - bar.n),
                on_cut=lambda: cut.append(True),
            )
            if packed is None:
                break
            runs += 1
            c = packing_cost(*packed)
            if best is None or c < best[0]:
                best = (c, k, *packed)
            if starts_deadline is not None and time.perf_counter() > starts_deadline:
                break
    finally:
        if bar is not None:
            bar.close()
    assert best is not None
    # a first start cut short means a huge instance, whose Lego set-up alone would overrun the limit
    want_lego = opts.extra.get("lego")
    skipped = want_lego is None and deadline is None and len(items) > LEGO_FLOOR_MAX_ITEMS
    if want_lego is not False and not skipped and not cut and (deadline is None or time.perf_counter() < deadline):
        lego = lego_pack(items, dim, support=opts.support, deadline=deadline, show=show)
        if lego is not None:
            c = packing_cost(*lego)
            if c < best[0]:
                best = (c, -1, np.asarray(lego[0], np.int64), np.asarray(lego[1], np.int64))
    extra = {"start": best[1], "starts_run": runs}
    if cut:
        extra["timed_out"] = True
    if skipped:
        extra["lego_skipped"] = True
    return SolveResult(best[2], best[3], extra)


def solve_ep_cpsat(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """``ep`` first, then CP-SAT with the ``ep`` packing as hint and upper bound, in the time left.

    ``opts.time_limit`` (default 10 s) covers both: ``ep`` may use half of it (a first start cut short
    completes with a row on the floor), CP-SAT gets the rest. The CP-SAT packing is kept unless it is worse than the hint.

    :return: the packing; ``extra`` holds the CP-SAT extras plus ``ep_seconds`` and ``ep_cost``.
    """
    from sb3_r2.baselines.cpsat import solve_cpsat  # here: ortools is optional (sb3-r2[solvers]), ep runs without it

    t0 = time.perf_counter()
    total = DEFAULT_CPSAT_TIME_LIMIT if opts.time_limit is None else float(opts.time_limit)
    ep = solve(items, dim, SolveOptions(**{**vars(opts), "time_limit": total / 2}))
    spent = time.perf_counter() - t0
    ep_cost = packing_cost(ep.positions, ep.sizes)
    res = solve_cpsat(
        items,
        dim,
        time_limit=max(0.1, total - spent),
        workers=opts.workers,
        support=opts.support,
        hint=(ep.positions, ep.sizes),
        upper_bound=ep_cost,
        seed=opts.seed,
    )
    extra = {**ep.extra, **res.extra, "ep_seconds": spent, "ep_cost": ep_cost}
    if packing_cost(np.asarray(res.positions), np.asarray(res.sizes)) > ep_cost:
        return SolveResult(ep.positions, ep.sizes, extra)
    return SolveResult(res.positions, res.sizes, extra)

"""The moves of ``ep``'s extreme points (Crainic, Perboli and Tadei 2008; :mod:`sb3_r2.baselines.extreme_points`)
found through a grid over the floor: each move is checked against the placed items near its footprint instead of
all of them, with the same moves in the same order. ``ep`` uses it from
:data:`~sb3_r2.baselines.extreme_points.GRID_MIN_PLACED` placed items.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["grid_moves_kernel"]


@nb.njit(cache=True, nogil=True)
def grid_moves_kernel(lo, hi, eps, orient, support):  # pragma: no cover - compiled
    """The moves of :mod:`~sb3_r2.baselines.extreme_points`' plain kernel, in its order, with each move checked
    against the placed items near its footprint (in the grid cells it meets) instead of against all of them.

    Every item the three checks can hit overlaps the move's footprint (open intervals): the drop height and the
    overlap check say so, and an item whose closed footprint holds the centre of gravity, which lies strictly inside
    the move's footprint, overlaps it too. So the moves are the same, and a point costs the items near it instead of
    all ``p`` (a packing of ``n`` items was cubic in ``n`` through this scan). The near items are found through a
    uniform grid over the floor (the first ``d - 1`` axes), cells about half the mean side of the placed items."""
    p, d = lo.shape
    g = d - 1
    e_n, r_n = eps.shape[0], orient.shape[0]
    tot = 0
    for j in range(p):
        for a in range(g):
            tot += hi[j, a] - lo[j, a]
    cs = max(1, tot // (2 * p * g))  # half the mean side: fewer far items listed, cells still few
    top = np.zeros(2, np.int64)  # the far face of the packing along each floor axis (a 2D packing: one axis)
    for a in range(g):
        for j in range(p):
            top[a] = max(top[a], hi[j, a])
    n_c = np.ones(2, np.int64)
    while True:
        for a in range(g):
            n_c[a] = (top[a] - 1) // cs + 1
        if n_c[0] * n_c[1] <= 4 * p + 16:  # thin items spread wide: coarser cells, not a grid larger than the packing
            break
        cs *= 2
    n_cells = n_c[0] * n_c[1]
    # the cells of each item, as compressed rows: cell c holds members[start[c]:start[c + 1]]
    c_lo = np.zeros((p, 2), np.int64)
    c_hi = np.zeros((p, 2), np.int64)
    start = np.zeros(n_cells + 1, np.int64)
    for j in range(p):
        for a in range(g):
            c_lo[j, a] = lo[j, a] // cs
            c_hi[j, a] = (hi[j, a] - 1) // cs
        for c0 in range(c_lo[j, 0], c_hi[j, 0] + 1):
            for c1 in range(c_lo[j, 1], c_hi[j, 1] + 1):
                start[c0 * n_c[1] + c1 + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(start[n_cells], np.int64)
    for j in range(p):
        for c0 in range(c_lo[j, 0], c_hi[j, 0] + 1):
            for c1 in range(c_lo[j, 1], c_hi[j, 1] + 1):
                c = c0 * n_c[1] + c1
                members[fill[c]] = j
                fill[c] += 1
    out_pos = np.empty((e_n * r_n, d), np.int64)
    out_o = np.empty(e_n * r_n, np.int64)
    near = np.empty(p, np.int64)
    seen = np.full(p, -1, np.int64)  # the last query that listed the item: each is listed once per query
    foot = np.empty(p, np.bool_)
    q_lo = np.zeros(2, np.int64)
    q_hi = np.zeros(2, np.int64)
    m = 0
    for e in range(e_n):
        for r in range(r_n):
            # a list per orientation, not one for all: a long item's rotations together span a square
            query = e * r_n + r
            n_near = 0
            empty = False
            for a in range(g):
                q_lo[a] = eps[e, a] // cs
                q_hi[a] = min(n_c[a] - 1, (eps[e, a] + orient[r, a] - 1) // cs)
                if q_lo[a] > q_hi[a]:
                    empty = True  # beyond the packing along this axis: no item near
            if not empty:
                for c0 in range(q_lo[0], q_hi[0] + 1):
                    for c1 in range(q_lo[1], q_hi[1] + 1):
                        c = c0 * n_c[1] + c1
                        for u in range(start[c], start[c + 1]):
                            j = members[u]
                            if seen[j] != query:
                                seen[j] = query
                                near[n_near] = j
                                n_near += 1
            # from here as the plain kernel, over the near items only
            z = 0
            for u in range(n_near):
                j = near[u]
                f = True
                for a in range(g):
                    if not (lo[j, a] < eps[e, a] + orient[r, a] and eps[e, a] < hi[j, a]):
                        f = False
                        break
                foot[u] = f
                if f and hi[j, g] <= eps[e, g] and hi[j, g] > z:
                    z = hi[j, g]
            ok = True
            for u in range(n_near):
                j = near[u]
                if foot[u] and lo[j, g] < z + orient[r, g] and hi[j, g] > z:
                    ok = False
                    break
            if ok and support and z > 0:
                ok = False
                for u in range(n_near):
                    j = near[u]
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

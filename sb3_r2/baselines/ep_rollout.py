"""The extreme-point greedy as a roll-out policy: complete a partial packing of :class:`~sb3_r2.envs.binpack.BinPackEnv`
from a search leaf, for the leaf-value mixing of :mod:`sb3_r2.search.leaf_mixing` (AlphaGo's ``z`` roll-out
outcome, Silver et al. 2016, with ``ep``'s greedy as the fast roll-out policy).

:func:`ep_complete` rebuilds the extreme points of the leaf's placed items (in their placement order, as
:func:`~sb3_r2.baselines.extreme_points.ep_pack` would have made them), then places the unplaced items in
``ep``'s first order (decreasing volume) at their cheapest extreme point, exactly as the greedy (``beam = 1``)
does. Its moves are ``ep``'s, not the env's candidates, so a completion need not be a path of the env; it is a
feasible packing all the same (the rules of ``--method ep``'s kernels). One numba kernel does the whole completion
(:func:`_complete_kernel`), 4x (3D-50) to 6x (2D-30) faster than the loop over ``ep``'s kernels it replaced
(``benchmarks/bench_rollout.py``), with the same packings (``tests/test_ep_rollout.py`` keeps that loop as the
reference). :class:`EpRollout` runs it on a batch of leaves and keeps the best completion per instance, a candidate
for the incumbent answer (:class:`~sb3_r2.baselines.rollout_base.CompletionRollout`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from sb3_r2.baselines.extreme_points import _add_points
from sb3_r2.baselines.rollout_base import CompletionRollout

__all__ = ["EpRollout", "ep_complete"]


@nb.njit(cache=True, nogil=True, inline="always")
def _cost(ext, d):  # pragma: no cover - compiled
    # bin_cost's float64 arithmetic in its order of operations, so that equal costs tie exactly as there
    if d == 2:
        return float(ext[0]) + float(ext[1])
    e0, e1, e2 = float(ext[0]), float(ext[1]), float(ext[2])
    return e0 * e1 + e1 * e2 + e0 * e2


@nb.njit(cache=True, nogil=True, inline="always")
def _beats(c, z, top, point, r, e, best_cost, best_pos, best_top, best_r, best_e, g):  # pragma: no cover - compiled
    """Whether the move at ``point`` (fallen to ``z``), orientation ``r``, ``e``-th point, has a smaller key than
    the best: ``_keys`` (bin cost, bottom, top, the other coordinates from axis ``g - 1`` down), then orientation,
    then point, i.e. the first of the stable ``np.lexsort`` over moves generated point by point."""
    if c != best_cost:
        return c < best_cost
    if z != best_pos[g]:
        return z < best_pos[g]
    if top != best_top:
        return top < best_top
    for a in range(g - 1, -1, -1):
        if point[a] != best_pos[a]:
            return point[a] < best_pos[a]
    if r != best_r:
        return r < best_r
    return e < best_e


@nb.njit(cache=True, nogil=True)
def _permutations(d):  # pragma: no cover - compiled
    """The permutations of ``range(d)`` in lexicographic order, as ``itertools.permutations`` gives them."""
    n_perm = 1
    for i in range(2, d + 1):
        n_perm *= i
    out = np.empty((n_perm, d), np.int64)
    cur = np.arange(d)
    for q in range(n_perm):
        out[q] = cur
        # next permutation: the longest non-increasing tail, swap its predecessor with the tail's next larger, reverse
        i = d - 2
        while i >= 0 and cur[i] >= cur[i + 1]:
            i -= 1
        if i < 0:
            break
        j = d - 1
        while cur[j] <= cur[i]:
            j -= 1
        cur[i], cur[j] = cur[j], cur[i]
        cur[i + 1 :] = cur[i + 1 :][::-1].copy()
    return out


@nb.njit(cache=True, nogil=True)
def _place(found, best_pos, orient, best_r, lo, hi, ext, out_pos, out_size, t, p, eps, n_e, new):  # pragma: no cover
    """Place the chosen move, orientation ``best_r`` at ``best_pos``, as packed item ``p`` and the completion's ``t``-th
    (with no legal move, ep_pack's fallback: beyond every item on the floor, always legal); returns the new number of
    extreme points. Shared by the completion kernels, once per placed item."""
    if not found:
        best_pos[:] = 0
        best_pos[0] = ext[0]
        best_r = 0
    for a in range(lo.shape[1]):
        lo[p, a] = best_pos[a]
        hi[p, a] = best_pos[a] + orient[best_r, a]
        ext[a] = max(ext[a], hi[p, a])
        out_pos[t, a] = best_pos[a]
        out_size[t, a] = orient[best_r, a]
    return _add_points(lo, hi, p + 1, eps, n_e, new)


@nb.njit(cache=True, nogil=True)
def _complete_kernel(todo, lo0, hi0, support):  # pragma: no cover - compiled
    """Corners and sizes of the items ``todo`` (rows in placement order) placed by the greedy after the placed prefix
    ``lo0``/``hi0`` (rows in placement order): the whole of the former Python loop over ``_moves_kernel``,
    ``_keys``, ``np.lexsort`` and ``_points_kernel``, with the same result.

    Per item, the move kept is the least of ``_keys`` (bin cost, bottom, top, the other coordinates from the
    next-to-last axis down), then orientation index, then point index: the first row of the stable ``np.lexsort``
    over the moves in their (point, orientation) order. That key is total, so the moves may be visited in any
    order (:func:`_beats`), and the best is kept without materialising them. A move whose key at the floor (a lower
    bound of its key: the fall only lowers an item, and the bin cost is monotone in the extents) cannot beat the
    best is skipped before its fall is computed, a fall that stops above the best's bottom ends as soon as it
    cannot win, and the overlap and support checks run only for moves that would win.
    """
    p0, d = lo0.shape
    g = d - 1
    n_t = todo.shape[0]
    lo = np.empty((p0 + n_t, d), np.int64)
    hi = np.empty((p0 + n_t, d), np.int64)
    ext = np.zeros(d, np.int64)
    for k in range(p0):
        for a in range(d):
            lo[k, a] = lo0[k, a]
            hi[k, a] = hi0[k, a]
            ext[a] = max(ext[a], hi0[k, a])
    # every placement adds d (d - 1) points at most
    eps = np.zeros((1 + (p0 + n_t) * d * (d - 1), d), np.int64)
    new = np.empty((d * (d - 1), d), np.int64)
    n_e = 1
    for k in range(1, p0 + 1):  # the points the greedy would hold after the prefix's placements
        n_e = _add_points(lo, hi, k, eps, n_e, new)
    perms = _permutations(d)
    orient = np.empty((perms.shape[0], d), np.int64)
    foot = np.empty(p0 + n_t, np.bool_)
    bound = np.empty(eps.shape[0] * perms.shape[0], np.float64)
    trial = np.empty(d, np.int64)
    best_pos = np.empty(d, np.int64)
    out_pos = np.empty((n_t, d), np.int64)
    out_size = np.empty((n_t, d), np.int64)
    p = p0
    for t in range(n_t):
        r_n = 0  # orientations(): distinct rotations, first occurrence in permutation order
        for q in range(perms.shape[0]):
            for a in range(d):
                orient[r_n, a] = todo[t, perms[q, a]]
            dup = False
            for r in range(r_n):
                same = True
                for a in range(d):
                    if orient[r, a] != orient[r_n, a]:
                        same = False
                        break
                if same:
                    dup = True
                    break
            if not dup:
                r_n += 1
        # the lower bound of every move's bin cost (the fall only lowers an item and the cost is monotone in the
        # extents); moves of the least bound go first, those on the floor first of all, so that a good move found
        # early prunes most of the others
        n_c = n_e * r_n
        least = np.inf
        for e in range(n_e):
            for r in range(r_n):
                for a in range(g):
                    trial[a] = max(ext[a], eps[e, a] + orient[r, a])
                trial[g] = max(ext[g], orient[r, g])
                bound[e * r_n + r] = _cost(trial, d)
                least = min(least, bound[e * r_n + r])
        found = False
        best_cost, best_r, best_e, best_top = 0.0, 0, 0, 0
        for q in range(3 * n_c):
            m = q % n_c
            e, r = m // r_n, m % r_n
            phase = 2 if bound[m] != least else (0 if eps[e, g] == 0 else 1)
            if phase != q // n_c:
                continue
            if found:
                # the key at the floor is a lower bound of the move's key, component by component
                if bound[m] > best_cost:
                    continue
                if bound[m] == best_cost and not _beats(
                    best_cost, 0, orient[r, g], eps[e], r, e, best_cost, best_pos, best_top, best_r, best_e, g
                ):
                    continue
            # a cost that cannot beat the best's: a fall that stops higher than the best's loses
            tight = found and bound[m] == best_cost
            # fall from the point onto the highest top below it (footprints overlap on open intervals)
            z = 0
            lost = False
            for j in range(p):
                f = True
                for a in range(g):
                    if not (lo[j, a] < eps[e, a] + orient[r, a] and eps[e, a] < hi[j, a]):
                        f = False
                        break
                foot[j] = f
                if f and hi[j, g] <= eps[e, g] and hi[j, g] > z:
                    z = hi[j, g]
                    if tight and z > best_pos[g]:
                        lost = True
                        break
            if lost:
                continue
            for a in range(g):
                trial[a] = max(ext[a], eps[e, a] + orient[r, a])
            trial[g] = max(ext[g], z + orient[r, g])
            c = _cost(trial, d)
            if found and not _beats(c, z, z + orient[r, g], eps[e], r, e, best_cost, best_pos, best_top, best_r, best_e, g):
                continue
            # the legality check of extreme_points._moves_kernel, written out: a shared inlined numba helper made this
            # kernel 8% slower (3D-50 side 30: 1.00 against 0.92 ms per roll-out, benchmarks/bench_rollout.py)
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
                found = True
                best_cost, best_r, best_e, best_top = c, r, e, z + orient[r, g]
                for a in range(g):
                    best_pos[a] = eps[e, a]
                best_pos[g] = z
        n_e = _place(found, best_pos, orient, best_r, lo, hi, ext, out_pos, out_size, t, p, eps, n_e, new)
        p += 1
    return out_pos, out_size


def ep_complete(items: np.ndarray, pos: np.ndarray, size: np.ndarray, placed: np.ndarray, *, support: bool = True):
    """Complete a partial packing with the extreme-point greedy.

    :param items: item dimensions, shape ``(N, d)``, gravity along the last axis.
    :param pos: corners of the placed items, shape ``(N, d)`` (rows of unplaced items are ignored).
    :param size: rotated sizes of the placed items, shape ``(N, d)``.
    :param placed: the placed items in their placement order, shape ``(P,)`` int.
    :param support: enforce centre-of-gravity support.
    :return: ``(positions, sizes)`` of the complete packing, shape ``(N, d)`` int64 each.
    """
    items = np.asarray(items, dtype=np.int64)
    n, d = items.shape
    placed = np.asarray(placed, dtype=np.int64)
    lo = np.ascontiguousarray(np.asarray(pos, dtype=np.int64)[placed])
    sz = np.ascontiguousarray(np.asarray(size, dtype=np.int64)[placed])
    free = np.ones(n, np.bool_)
    free[placed] = False
    rest = np.flatnonzero(free)  # np.setdiff1d(np.arange(n), placed), without its sort: 40 us of a 100 us roll-out
    vol = np.prod(items[rest], axis=1).astype(np.float64)
    srt = -np.sort(-items[rest], axis=1)
    rest = rest[np.lexsort((rest, -srt[:, 0], -vol))]  # ep's first start: decreasing volume, then longest side
    out_pos = np.empty((n, d), np.int64)
    out_size = np.empty((n, d), np.int64)
    out_pos[placed], out_size[placed] = lo, sz
    if len(rest):
        out_pos[rest], out_size[rest] = _complete_kernel(np.ascontiguousarray(items[rest]), lo, lo + sz, bool(support))
    return out_pos, out_size


class EpRollout(CompletionRollout):
    """Roll-outs of a batch of :class:`~sb3_r2.envs.binpack.BinPackState` leaves with :func:`ep_complete` (the
    protocol of :class:`~sb3_r2.baselines.rollout_base.CompletionRollout`), 2D or 3D.

    :param dim: the env's dimension (2 or 3); states are in internal 3D coordinates.
    :param support: enforce centre-of-gravity support (the env's setting).
    """

    name = "ep"

    def complete(self, items: np.ndarray, pos: np.ndarray, size: np.ndarray, placed: np.ndarray):
        return ep_complete(items, pos, size, placed, support=self.support)

"""The extreme-point greedy with a contact-area merit, as a roll-out policy of ``--method r2`` (2D and 3D).

The moves are ``ep``'s (:mod:`sb3_r2.baselines.ep_rollout`: the extreme points of the packing, every orientation,
the item falling along the last axis, the env's overlap and support rules), in ``ep``'s item order (decreasing
volume, then longest side), but among the moves of least bin cost the one kept touches most: the area of the item's
faces that lie on the floor, on the walls ``x = 0``/``y = 0``, on the faces of the current minimal bin, or on placed
items' faces (the "touching perimeter" merit of Lodi, Martello and Vigo 1999, "Heuristic and metaheuristic approaches
for a class of two-dimensional bin packing problems", and its 3D use as contact area in Crainic, Perboli and Tadei
2008's extreme-point rules). Ties then go as ``ep``'s: lower bottom, lower top, lower coordinates, orientation, point.
``ep`` itself breaks the ties of equal cost by the bottom first, so the two greedies part as soon as an item fits
inside the current bin in several places: this one fills corners and gaps, ``ep`` fills the lowest layer.

One numba kernel (:func:`_contact_kernel`) does the whole completion.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from sb3_r2.baselines.ep_rollout import _cost, _permutations, _place
from sb3_r2.baselines.extreme_points import _add_points
from sb3_r2.baselines.rollout_base import CompletionRollout

__all__ = ["ContactRollout", "contact_complete"]


@nb.njit(cache=True, nogil=True)
def _contact(lo, hi, p, box_lo, box_hi, ext):  # pragma: no cover - compiled
    """Area of the faces of the box ``[box_lo, box_hi)`` that touch the floor and walls (coordinate 0), the faces of
    the minimal bin ``ext`` or one of the ``p`` placed items (a length in 2D)."""
    d = box_lo.shape[0]
    total = 0.0
    for a in range(d):
        face = 1.0
        for b in range(d):
            if b != a:
                face *= float(box_hi[b] - box_lo[b])
        if box_lo[a] == 0:
            total += face
        if box_hi[a] == ext[a]:
            total += face
        for j in range(p):
            if hi[j, a] != box_lo[a] and lo[j, a] != box_hi[a]:
                continue
            share = 1.0
            for b in range(d):
                if b != a:
                    o = min(hi[j, b], box_hi[b]) - max(lo[j, b], box_lo[b])
                    if o <= 0:
                        share = 0.0
                        break
                    share *= float(o)
            total += share
    return total


@nb.njit(cache=True, nogil=True)
def _contact_kernel(todo, lo0, hi0, support):  # pragma: no cover - compiled
    """Corners and sizes of the items ``todo`` (rows in placement order) placed by the contact greedy after the placed
    prefix ``lo0``/``hi0`` (rows in placement order)."""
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
    eps = np.zeros((1 + (p0 + n_t) * d * (d - 1), d), np.int64)
    new = np.empty((d * (d - 1), d), np.int64)
    n_e = 1
    for k in range(1, p0 + 1):
        n_e = _add_points(lo, hi, k, eps, n_e, new)
    perms = _permutations(d)
    orient = np.empty((perms.shape[0], d), np.int64)
    trial = np.empty(d, np.int64)
    box_lo = np.empty(d, np.int64)
    box_hi = np.empty(d, np.int64)
    new_ext = np.empty(d, np.int64)
    best_pos = np.zeros(d, np.int64)
    out_pos = np.empty((n_t, d), np.int64)
    out_size = np.empty((n_t, d), np.int64)
    p = p0
    for t in range(n_t):
        r_n = 0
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
        found = False
        best_cost, best_touch, best_r = 0.0, 0.0, 0
        for e in range(n_e):
            for r in range(r_n):
                if found:  # the cost at the floor bounds the move's cost from below
                    for a in range(g):
                        trial[a] = max(ext[a], eps[e, a] + orient[r, a])
                    trial[g] = max(ext[g], orient[r, g])
                    if _cost(trial, d) > best_cost:
                        continue
                z = 0
                for j in range(p):
                    f = True
                    for a in range(g):
                        if not (lo[j, a] < eps[e, a] + orient[r, a] and eps[e, a] < hi[j, a]):
                            f = False
                            break
                    if f and hi[j, g] <= eps[e, g] and hi[j, g] > z:
                        z = hi[j, g]
                for a in range(g):
                    box_lo[a] = eps[e, a]
                box_lo[g] = z
                for a in range(d):
                    box_hi[a] = box_lo[a] + orient[r, a]
                    new_ext[a] = max(ext[a], box_hi[a])
                c = _cost(new_ext, d)
                if found and c > best_cost:
                    continue
                ok = True
                for j in range(p):
                    inter = True
                    for a in range(d):
                        if not (lo[j, a] < box_hi[a] and box_lo[a] < hi[j, a]):
                            inter = False
                            break
                    if inter:
                        ok = False
                        break
                if ok and support and z > 0:
                    ok = False
                    for j in range(p):
                        if hi[j, g] == z:
                            inside = True
                            for a in range(g):
                                c2 = box_lo[a] + box_hi[a]
                                if c2 < 2 * lo[j, a] or c2 > 2 * hi[j, a]:
                                    inside = False
                                    break
                            if inside:
                                ok = True
                                break
                if not ok:
                    continue
                touch = _contact(lo, hi, p, box_lo, box_hi, new_ext)
                if found:
                    if c == best_cost:
                        if touch < best_touch:
                            continue
                        if touch == best_touch:
                            # ep's order of the rest: bottom, top, the other coordinates from axis g - 1 down
                            key_new = False
                            if box_lo[g] != best_pos[g]:
                                key_new = box_lo[g] < best_pos[g]
                            elif box_hi[g] != best_pos[g] + orient[best_r, g]:
                                key_new = box_hi[g] < best_pos[g] + orient[best_r, g]
                            else:
                                for a in range(g - 1, -1, -1):
                                    if box_lo[a] != best_pos[a]:
                                        key_new = box_lo[a] < best_pos[a]
                                        break
                            if not key_new:
                                continue
                found = True
                best_cost, best_touch, best_r = c, touch, r
                for a in range(d):
                    best_pos[a] = box_lo[a]
        n_e = _place(found, best_pos, orient, best_r, lo, hi, ext, out_pos, out_size, t, p, eps, n_e, new)
        p += 1
    return out_pos, out_size


def contact_complete(items: np.ndarray, pos: np.ndarray, size: np.ndarray, placed: np.ndarray, *, support: bool = True):
    """Complete a partial packing with the contact greedy (arguments and result as
    :func:`~sb3_r2.baselines.ep_rollout.ep_complete`'s)."""
    items = np.asarray(items, dtype=np.int64)
    n, d = items.shape
    placed = np.asarray(placed, dtype=np.int64)
    lo = np.ascontiguousarray(np.asarray(pos, dtype=np.int64)[placed])
    sz = np.ascontiguousarray(np.asarray(size, dtype=np.int64)[placed])
    free = np.ones(n, np.bool_)
    free[placed] = False
    rest = np.flatnonzero(free)
    vol = np.prod(items[rest], axis=1).astype(np.float64)
    srt = -np.sort(-items[rest], axis=1)
    rest = rest[np.lexsort((rest, -srt[:, 0], -vol))]
    out_pos = np.empty((n, d), np.int64)
    out_size = np.empty((n, d), np.int64)
    out_pos[placed], out_size[placed] = lo, sz
    if len(rest):
        out_pos[rest], out_size[rest] = _contact_kernel(np.ascontiguousarray(items[rest]), lo, lo + sz, bool(support))
    return out_pos, out_size


class ContactRollout(CompletionRollout):
    """Roll-outs of leaves with :func:`contact_complete` (the protocol of
    :class:`~sb3_r2.baselines.rollout_base.CompletionRollout`), 2D or 3D.

    :param dim: the env's dimension (2 or 3).
    :param support: enforce centre-of-gravity support (the env's setting).
    """

    name = "ep-contact"

    def complete(self, items: np.ndarray, pos: np.ndarray, size: np.ndarray, placed: np.ndarray):
        return contact_complete(items, pos, size, placed, support=self.support)

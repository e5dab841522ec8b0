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

#: the roof of a box with nothing above it
_NO_ROOF = np.iinfo(np.int64).max


@nb.njit(cache=True, nogil=True)
def _contact(lo, hi, p, box_lo, box_hi, ext):  # pragma: no cover - compiled
    """Area of the faces of the box ``[box_lo, box_hi)`` that touch the floor and walls (coordinate 0), the faces of
    the minimal bin ``ext`` or one of the ``p`` placed items (a length in 2D).

    One pass over the items: an item shares a face with the box along axis ``a`` exactly when their intervals along
    ``a`` meet end to end (overlap 0) and overlap (positively) along every other axis; an item apart along some axis
    (negative overlap) is left as soon as that axis is seen. The areas are integers, so the float sum is exact
    whatever its order."""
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
        share = 1.0
        touching = -1
        for b in range(d):
            o = min(hi[j, b], box_hi[b]) - max(lo[j, b], box_lo[b])
            if o < 0 or (o == 0 and touching >= 0):
                touching = -2
                break
            if o == 0:
                touching = b
            else:
                share *= float(o)
        if touching >= 0:
            total += share
    return total


@nb.njit(cache=True, nogil=True, inline="always")
def _contact_beats(c, touch, low, top, e, r, best_cost, best_touch, best_pos, best_top, best_e, best_r, g):  # pragma: no cover
    """Whether a move beats the best: lower cost, then more contact, then ``ep``'s order of the rest (bottom, top,
    the other coordinates from axis ``g - 1`` down), then the lower point index, then the lower orientation index (the
    first in a visit of the points in order, each point's orientations in order)."""
    if c != best_cost:
        return c < best_cost
    if touch != best_touch:
        return touch > best_touch
    if low[g] != best_pos[g]:
        return low[g] < best_pos[g]
    if top != best_top:
        return top < best_top
    for a in range(g - 1, -1, -1):
        if low[a] != best_pos[a]:
            return low[a] < best_pos[a]
    if e != best_e:
        return e < best_e
    return r < best_r


@nb.njit(cache=True, nogil=True)
def _contact_kernel(todo, lo0, hi0, support):  # pragma: no cover - compiled
    """Corners and sizes of the items ``todo`` (rows in placement order) placed by the contact greedy after the placed
    prefix ``lo0``/``hi0`` (rows in placement order).

    Per item, the move kept is the least of a total key (:func:`_contact_beats`), so the moves may be visited in any
    order: those whose cost at the floor (a lower bound of their cost: the fall only lowers an item, and the bin cost
    is monotone in the extents) is the least go first, so that the best cost is found early and a move whose bound
    exceeds it is skipped before its fall; a fall that lifts the cost past the best ends there, the overlap check
    reads only the items under the move's footprint (found by the fall), and the contact is computed for legal moves
    of the best cost only. The packings are those of the kernel's first version, which visited every move in point
    then orientation order and evaluated each in full (``tests/test_contact_rollout.py`` keeps it as the reference).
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
    bound = np.empty(eps.shape[0], np.float64)
    zr = np.empty(perms.shape[0], np.int64)
    roof = np.empty(perms.shape[0], np.int64)
    held = np.empty(perms.shape[0], np.bool_)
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
        least = np.inf
        for e in range(n_e):
            low = np.inf
            for r in range(r_n):
                for a in range(g):
                    trial[a] = max(ext[a], eps[e, a] + orient[r, a])
                trial[g] = max(ext[g], orient[r, g])
                low = min(low, _cost(trial, d))
            bound[e] = low
            least = min(least, low)
        found = False
        best_cost, best_touch, best_r, best_e, best_top = 0.0, 0.0, 0, 0, 0
        for q in range(2 * n_e):
            e = q % n_e
            if (bound[e] != least) != (q >= n_e):  # the points of the least bound first, then the others
                continue
            if found and bound[e] > best_cost:
                continue
            # every orientation's fall, overlap and support in one pass over the items: an item can only hold, or
            # be in the way of, a box at this point if it reaches past the point along the footprint's axes
            for r in range(r_n):
                zr[r], roof[r], held[r] = 0, _NO_ROOF, False
            for j in range(p):
                past = True
                for a in range(g):
                    if not eps[e, a] < hi[j, a]:
                        past = False
                        break
                if not past:
                    continue
                below = hi[j, g] <= eps[e, g]
                for r in range(r_n):
                    f = True
                    for a in range(g):
                        if not lo[j, a] < eps[e, a] + orient[r, a]:
                            f = False
                            break
                    if not f:  # the footprints do not overlap (open intervals)
                        continue
                    if not below:  # the lowest bottom above the point caps the box
                        roof[r] = min(roof[r], lo[j, g])
                    elif hi[j, g] >= zr[r] and (hi[j, g] > zr[r] or not held[r]):
                        # the highest top below the point: the box falls onto it; does one of those tops hold it?
                        inside = True
                        for a in range(g):
                            c2 = 2 * eps[e, a] + orient[r, a]
                            if c2 < 2 * lo[j, a] or c2 > 2 * hi[j, a]:
                                inside = False
                                break
                        held[r] = inside or (held[r] and hi[j, g] == zr[r])
                        zr[r] = hi[j, g]
            for r in range(r_n):
                z = zr[r]
                if roof[r] < z + orient[r, g] or (support and z > 0 and not held[r]):
                    continue
                for a in range(g):
                    box_lo[a] = eps[e, a]
                box_lo[g] = z
                for a in range(d):
                    box_hi[a] = box_lo[a] + orient[r, a]
                    new_ext[a] = max(ext[a], box_hi[a])
                c = _cost(new_ext, d)
                if found and c > best_cost:
                    continue
                touch = _contact(lo, hi, p, box_lo, box_hi, new_ext)
                if found and not _contact_beats(
                    c, touch, box_lo, box_hi[g], e, r, best_cost, best_touch, best_pos, best_top, best_e, best_r, g
                ):
                    continue
                found = True
                best_cost, best_touch, best_r, best_e, best_top = c, touch, r, e, box_hi[g]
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

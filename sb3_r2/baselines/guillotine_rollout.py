"""A guillotine completion for 2D bin packing, as a roll-out policy of ``--method r2`` (2D only).

Jylanki's guillotine packer (J. Jylanki 2010, "A thousand ways to pack the bin - a practical approach to
two-dimensional rectangle bin packing", sec. 3), adapted to the env's open bin and gravity:

- *Bin.* Width ``W = max(ceil(sqrt(A)), widest placed extent, every item's short side)`` (area ``A``: a square bin
  when the items tile one, as the generator's do) and a target height ``H = max(ceil(A / W), highest placed top)``;
  above ``H`` the bin goes on (one free rectangle reaches far above every item), so every item fits somewhere.
- *Free rectangles.* Disjoint, covering the free space of the bin: the bin minus the leaf's placed items (each cut out
  of the rectangles it meets by four guillotine pieces: left and right strips of full height, below and above it),
  so the completion starts from the env's partial state.
- *Choice.* Each unplaced item, in decreasing area (then longest side; the order of ``rectpack``'s ``SORT_AREA``),
  goes at the bottom-left corner of a free rectangle it fits in, in either orientation, where the placement that
  stays within ``H`` first, then by the fit rule measured inside ``H``: best area fit (``"baf"``: least leftover area,
  then least leftover short side) or best short side fit (``"bssf"``: least leftover short side, then long side),
  then lowest, then leftmost, then orientation. With support, a placement off the floor must have its centre of
  gravity on the top of a placed item (the env's rule), so the bottom-left corner of a rectangle that only a cut
  bounds from below may be refused there.
- *Split.* The rectangle the item took is split in two along the item's top or right side by the split rule
  (``"slas"``: shorter leftover axis, ``"minas"``: minimise the smaller piece's area, Jylanki's ``SplitMinimizeArea``),
  leftover heights measured inside ``H``; then adjacent rectangles of the same width (or height) are merged once
  (Jylanki's rectangle merge).
- *Fallback.* An item that fits nowhere legally goes on the floor beyond every item (always legal, as in ``ep``).

One numba kernel (:func:`_guillotine_kernel`) does the whole completion. The result is feasible (non-overlapping by the
disjoint free rectangles, supported by the check above); ``tests/test_rollouts.py`` checks it with the env's verifier.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sb3_r2.baselines.rollout_base import CompletionRollout

__all__ = ["FIT_RULES", "SPLIT_RULES", "GuillotineRollout", "guillotine_complete"]

#: fit rules by name (kernel codes)
FIT_RULES = {"baf": 0, "bssf": 1}
#: split rules by name (kernel codes)
SPLIT_RULES = {"slas": 0, "minas": 1}


@nb.njit(cache=True, nogil=True)
def _grow(free, n_f):  # pragma: no cover - compiled
    out = np.empty((2 * free.shape[0] + 8, 4), np.int64)
    out[:n_f] = free[:n_f]
    return out


@nb.njit(cache=True, nogil=True)
def _cut_out(free, n_f, x0, y0, x1, y1):  # pragma: no cover - compiled
    """Cut the box ``[x0, x1) x [y0, y1)`` out of the free rectangles (rows ``x, y, w, h``): every rectangle it meets
    is replaced by its left and right strips (full height) and the pieces below and above the box. Returns the
    (possibly reallocated) buffer and the new count."""
    i = 0
    while i < n_f:
        x, y, w, h = free[i, 0], free[i, 1], free[i, 2], free[i, 3]
        if not (x < x1 and x0 < x + w and y < y1 and y0 < y + h):
            i += 1
            continue
        free[i] = free[n_f - 1]  # the last row takes its place, and is looked at next
        n_f -= 1
        if free.shape[0] < n_f + 4:
            free = _grow(free, n_f)
        cx0, cx1 = max(x, x0), min(x + w, x1)
        if x0 > x:
            free[n_f, 0], free[n_f, 1], free[n_f, 2], free[n_f, 3] = x, y, x0 - x, h
            n_f += 1
        if x1 < x + w:
            free[n_f, 0], free[n_f, 1], free[n_f, 2], free[n_f, 3] = x1, y, x + w - x1, h
            n_f += 1
        if y0 > y:
            free[n_f, 0], free[n_f, 1], free[n_f, 2], free[n_f, 3] = cx0, y, cx1 - cx0, y0 - y
            n_f += 1
        if y1 < y + h:
            free[n_f, 0], free[n_f, 1], free[n_f, 2], free[n_f, 3] = cx0, y1, cx1 - cx0, y + h - y1
            n_f += 1
        # the pieces were appended after row n_f - k; they do not meet the box, so scanning on from i is right
    return free, n_f


@nb.njit(cache=True, nogil=True)
def _merge(free, n_f):  # pragma: no cover - compiled
    """One pass of Jylanki's merge: two rectangles that share a full side become one. Returns the new count."""
    i = 0
    while i < n_f:
        j = i + 1
        merged = False
        while j < n_f:
            xi, yi, wi, hi = free[i, 0], free[i, 1], free[i, 2], free[i, 3]
            xj, yj, wj, hj = free[j, 0], free[j, 1], free[j, 2], free[j, 3]
            if xi == xj and wi == wj and (yi + hi == yj or yj + hj == yi):
                free[i, 1], free[i, 3] = min(yi, yj), hi + hj
                merged = True
            elif yi == yj and hi == hj and (xi + wi == xj or xj + wj == xi):
                free[i, 0], free[i, 2] = min(xi, xj), wi + wj
                merged = True
            if merged:
                free[j] = free[n_f - 1]
                n_f -= 1
                merged = False
            else:
                j += 1
        i += 1
    return n_f


@nb.njit(cache=True, nogil=True)
def _guillotine_kernel(todo, lo0, hi0, width, target, support, fit, split):  # pragma: no cover - compiled
    """Corners and sizes of the items ``todo`` (rows ``(a, b)`` in placement order) placed after the prefix
    ``lo0``/``hi0``, in a bin of width ``width`` and target height ``target`` (module docstring)."""
    p0 = lo0.shape[0]
    n_t = todo.shape[0]
    lo = np.empty((p0 + n_t, 2), np.int64)
    hi = np.empty((p0 + n_t, 2), np.int64)
    ext0 = 0
    top = target
    for k in range(p0):
        lo[k, 0], lo[k, 1], hi[k, 0], hi[k, 1] = lo0[k, 0], lo0[k, 1], hi0[k, 0], hi0[k, 1]
        ext0 = max(ext0, hi0[k, 0])
        top = max(top, hi0[k, 1])
    for t in range(n_t):
        top += max(todo[t, 0], todo[t, 1])
    big = top + 1  # the free space above every item that could ever be placed
    free = np.empty((4 * (p0 + n_t) + 8, 4), np.int64)
    free[0, 0], free[0, 1], free[0, 2], free[0, 3] = 0, 0, width, big
    n_f = 1
    for k in range(p0):
        free, n_f = _cut_out(free, n_f, lo[k, 0], lo[k, 1], hi[k, 0], hi[k, 1])
    out_pos = np.empty((n_t, 2), np.int64)
    out_size = np.empty((n_t, 2), np.int64)
    p = p0
    for t in range(n_t):
        found = False
        b_over, b_k1, b_k2, b_y, b_x, b_f = 0, 0.0, 0.0, 0, 0, 0
        b_w, b_h, b_right = 0, 0, False
        for f in range(n_f):
            y, w, h = free[f, 1], free[f, 2], free[f, 3]
            h_in = min(y + h, target) - y  # the rectangle's height inside the target (negative above it)
            for q in range(4):
                r, right = q % 2, q >= 2
                ow, oh = (todo[t, 0], todo[t, 1]) if r == 0 else (todo[t, 1], todo[t, 0])
                if r == 1 and ow == oh:
                    continue
                if ow > w or oh > h or (right and (ow == w or y == 0)):
                    continue
                x = free[f, 0] + w - ow if right else free[f, 0]
                over = max(y + oh, target)  # a placement within the target height first, else the lowest top
                lw, lh = w - ow, h_in - oh
                if fit == 0:
                    k1, k2 = float(w) * float(h_in) - float(ow) * float(oh), float(min(lw, lh))
                else:
                    k1, k2 = float(min(lw, lh)), float(max(lw, lh))
                if found:
                    if over != b_over:
                        if over > b_over:
                            continue
                    elif k1 != b_k1:
                        if k1 > b_k1:
                            continue
                    elif k2 != b_k2:
                        if k2 > b_k2:
                            continue
                    elif y != b_y:
                        if y > b_y:
                            continue
                    elif x != b_x:
                        if x > b_x:
                            continue
                    else:
                        continue  # the same corner: the first orientation (or rectangle) stays
                if support and y > 0:
                    ok = False
                    c2 = 2 * x + ow
                    for j in range(p):
                        if hi[j, 1] == y and 2 * lo[j, 0] <= c2 and c2 <= 2 * hi[j, 0]:
                            ok = True
                            break
                    if not ok:
                        continue
                found = True
                b_over, b_k1, b_k2, b_y, b_x, b_f, b_w, b_h, b_right = over, k1, k2, y, x, f, ow, oh, right
        if found:
            x, y, w, h = free[b_f, 0], free[b_f, 1], free[b_f, 2], free[b_f, 3]
            lw = w - b_w
            lh = min(y + h, target) - y - b_h  # leftover height inside the target, as the fit measured it
            if split == 0:
                horizontal = lw <= lh
            else:
                horizontal = b_w * lh > lw * b_h
            free[b_f] = free[n_f - 1]
            n_f -= 1
            if free.shape[0] < n_f + 2:
                free = _grow(free, n_f)
            # the item in the bottom-left corner (or bottom-right: the mirror image of the same cuts)
            ix, sx = (x + lw, x) if b_right else (x, x + b_w)
            if h - b_h > 0:  # above the item: the full width (horizontal cut) or the item's
                free[n_f, 0], free[n_f, 1], free[n_f, 2], free[n_f, 3] = (
                    x if horizontal else ix,
                    y + b_h,
                    w if horizontal else b_w,
                    h - b_h,
                )
                n_f += 1
            if lw > 0:  # beside the item: its height (horizontal cut) or the full height
                free[n_f, 0], free[n_f, 1], free[n_f, 2], free[n_f, 3] = sx, y, lw, b_h if horizontal else h
                n_f += 1
            n_f = _merge(free, n_f)
            px, py = ix, y
        else:  # beyond every item on the floor: always legal
            ext = ext0
            for j in range(p):
                ext = max(ext, hi[j, 0])
            px, py, b_w, b_h = ext, 0, todo[t, 0], todo[t, 1]
            free, n_f = _cut_out(free, n_f, px, py, px + b_w, py + b_h)
        lo[p, 0], lo[p, 1], hi[p, 0], hi[p, 1] = px, py, px + b_w, py + b_h
        out_pos[t, 0], out_pos[t, 1], out_size[t, 0], out_size[t, 1] = px, py, b_w, b_h
        p += 1
    return out_pos, out_size


@nb.njit(cache=True, nogil=True)
def _settle(lo0, hi0, pos, size):  # pragma: no cover - compiled
    """Drop the items ``pos``/``size`` (placed after the prefix ``lo0``/``hi0``, overlapping nothing) as low as they go,
    in order of their bottom, the prefix staying put (``rectpack_portfolio.settle`` with a fixed prefix); return
    whether every dropped item then has its centre of gravity on the top of an item or on the floor."""
    p0, n_t = lo0.shape[0], pos.shape[0]
    n = p0 + n_t
    x0 = np.empty(n, np.int64)
    x1 = np.empty(n, np.int64)
    y0 = np.empty(n, np.int64)
    y1 = np.empty(n, np.int64)
    for k in range(p0):
        x0[k], x1[k], y0[k], y1[k] = lo0[k, 0], hi0[k, 0], lo0[k, 1], hi0[k, 1]
    for t in range(n_t):
        x0[p0 + t], x1[p0 + t], y0[p0 + t], y1[p0 + t] = pos[t, 0], pos[t, 0] + size[t, 0], pos[t, 1], pos[t, 1] + size[t, 1]
    done = np.zeros(n, np.bool_)
    for i in np.argsort(y0, kind="mergesort"):
        if i >= p0:
            z = 0
            for j in range(n):
                if done[j] and x0[j] < x1[i] and x0[i] < x1[j] and y1[j] > z:
                    z = y1[j]
            y1[i] = z + y1[i] - y0[i]
            y0[i] = z
            pos[i - p0, 1] = z
        done[i] = True
    for i in range(p0, n):
        if y0[i] == 0:
            continue
        ok = False
        c2 = x0[i] + x1[i]
        for j in range(n):
            if j != i and y1[j] == y0[i] and 2 * x0[j] <= c2 and c2 <= 2 * x1[j]:
                ok = True
                break
        if not ok:
            return False
    return True


def guillotine_complete(
    items: np.ndarray,
    pos: np.ndarray,
    size: np.ndarray,
    placed: np.ndarray,
    *,
    support: bool = True,
    fit: str = "baf",
    split: str = "minas",
    order: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Complete a partial 2D packing with the guillotine packer (module docstring).

    :param items: item dimensions, shape ``(N, 2)``, gravity along the last axis.
    :param pos: corners of the placed items, shape ``(N, 2)`` (rows of unplaced items are ignored).
    :param size: rotated sizes of the placed items, shape ``(N, 2)``.
    :param placed: the placed items in their placement order, shape ``(P,)`` int.
    :param support: enforce centre-of-gravity support.
    :param fit: ``"baf"`` (best area fit) or ``"bssf"`` (best short side fit).
    :param split: ``"minas"`` (minimise area) or ``"slas"`` (shorter leftover axis).
    :param order: the unplaced items in the order to place them; ``None``: decreasing area, then longest side.
    :return: ``(positions, sizes)`` of the complete packing, shape ``(N, 2)`` int64 each.
    :raises ValueError: items that are not 2D, an unknown rule, or an order that is not the unplaced items.
    """
    items = np.asarray(items, dtype=np.int64)
    if items.ndim != 2 or items.shape[1] != 2:
        raise ValueError(f"the guillotine completion packs 2D items, got shape {items.shape}")
    if fit not in FIT_RULES or split not in SPLIT_RULES:
        raise ValueError(
            f"unknown guillotine rule {fit!r}/{split!r}; fit: {', '.join(FIT_RULES)}, split: {', '.join(SPLIT_RULES)}"
        )
    n = len(items)
    placed = np.asarray(placed, dtype=np.int64)
    lo = np.ascontiguousarray(np.asarray(pos, dtype=np.int64)[placed])
    sz = np.ascontiguousarray(np.asarray(size, dtype=np.int64)[placed])
    free = np.ones(n, np.bool_)
    free[placed] = False
    if order is None:
        rest = np.flatnonzero(free)
        area = np.prod(items[rest], axis=1).astype(np.float64)
        rest = rest[np.lexsort((rest, -items[rest].max(axis=1), -area))]
    else:
        rest = np.asarray(order, dtype=np.int64)
        if sorted(rest.tolist()) != np.flatnonzero(free).tolist():
            raise ValueError("order must list every unplaced item once")
    out_pos = np.empty((n, 2), np.int64)
    out_size = np.empty((n, 2), np.int64)
    out_pos[placed], out_size[placed] = lo, sz
    if len(rest):
        area = int(np.prod(items, axis=1).sum())
        width = math.isqrt(area)
        width = max(width + (width * width < area), int(items.min(axis=1).max()))
        if len(placed):
            width = max(width, int((lo + sz)[:, 0].max()))
        target = -(-area // width)
        if len(placed):
            target = max(target, int((lo + sz)[:, 1].max()))
        todo, rules = np.ascontiguousarray(items[rest]), (FIT_RULES[fit], SPLIT_RULES[split])
        # packed free of support and dropped, as rectpack's layouts are settled; the supported packer when that
        # leaves an item off its support
        p, s = _guillotine_kernel(todo, lo, lo + sz, width, target, False, *rules)
        if not _settle(lo, lo + sz, p, s) and support:
            p, s = _guillotine_kernel(todo, lo, lo + sz, width, target, True, *rules)
        out_pos[rest], out_size[rest] = p, s
    return out_pos, out_size


class GuillotineRollout(CompletionRollout):
    """Roll-outs of 2D leaves with :func:`guillotine_complete` (the protocol of
    :class:`~sb3_r2.baselines.rollout_base.CompletionRollout`).

    :param dim: must be 2.
    :param support: enforce centre-of-gravity support (the env's setting).
    :param fit: the fit rule, ``"baf"`` or ``"bssf"``.
    :param split: the split rule, ``"minas"`` or ``"slas"``.
    :raises ValueError: a dimension other than 2, or an unknown rule.
    """

    def __init__(self, dim: int, *, support: bool = True, fit: str = "baf", split: str = "minas") -> None:
        if int(dim) != 2:
            raise ValueError(f"the guillotine roll-out packs 2D instances, not {dim}D")
        if fit not in FIT_RULES or split not in SPLIT_RULES:
            raise ValueError(f"unknown guillotine rule {fit!r}/{split!r}")
        super().__init__(dim, support=support)
        self.fit, self.split = fit, split
        names = {("baf", "minas"): "guillotine", ("bssf", "slas"): "guillotine-bssf"}
        self.name = names.get((fit, split), f"guillotine-{fit}-{split}")

    def complete(self, items: np.ndarray, pos: np.ndarray, size: np.ndarray, placed: np.ndarray):
        return guillotine_complete(items, pos, size, placed, support=self.support, fit=self.fit, split=self.split)

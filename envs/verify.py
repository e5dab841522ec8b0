"""Independent verification of a complete packing (:func:`check_packing`), for tests, the solve runner and the
benchmarks: plain numpy that shares no code with the candidate kernel of :mod:`sb3_r2.envs.geometry`, so a bug
there cannot hide itself here. Gravity is along the last axis, as in the env.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_LISTED_OVERLAPS", "check_packing"]


def check_packing(items: np.ndarray, positions: np.ndarray, sizes: np.ndarray, *, support: bool = True) -> list[str]:
    """Independent feasibility check of a complete packing (plain numpy, no shared code with the kernel).

    Checks: one placement per item, integer non-negative positions, sizes are rotations of the item,
    no two items overlap (positive-volume intersection), and with ``support`` every item off the floor
    has its centre of gravity in the closed footprint of an item whose top touches its bottom. Gravity
    is along the last axis.

    :param items: item dimensions, shape ``(N, dim)``.
    :param positions: shape ``(N, dim)``, row ``i`` is the corner of item ``i``.
    :param sizes: shape ``(N, dim)``, row ``i`` is the rotated size of item ``i``.
    :return: human-readable violations; empty means feasible.
    """
    items = np.asarray(items)
    pos = np.asarray(positions)
    siz = np.asarray(sizes)
    errors: list[str] = []
    if pos.shape != items.shape or siz.shape != items.shape:
        return [f"expected positions and sizes of shape {items.shape}, got {pos.shape} and {siz.shape}"]
    if not (np.issubdtype(pos.dtype, np.integer) or np.all(np.mod(pos, 1) == 0)):
        errors.append("positions are not integers")
    pos = pos.astype(np.int64)
    siz = siz.astype(np.int64)
    if (pos < 0).any():
        errors.append("negative position")
    for i in range(len(items)):
        if sorted(siz[i].tolist()) != sorted(np.asarray(items[i]).tolist()):
            errors.append(f"item {i}: size {siz[i].tolist()} is not a rotation of {np.asarray(items[i]).tolist()}")
    lo, hi = pos, pos + siz
    n, d = items.shape
    errors += [f"items {i} and {j} overlap" for i, j in _overlapping_pairs(lo, hi)]
    if support:
        g = d - 1
        # items by the height of their top: an item can only rest on those whose top is at its bottom
        by_top: dict[int, np.ndarray] = {}
        order = np.argsort(hi[:, g], kind="stable")
        tops, starts = np.unique(hi[order, g], return_index=True)
        for t, group in zip(tops.tolist(), np.split(order, starts[1:])):
            by_top[t] = group
        for i in range(n):
            if lo[i, g] == 0:
                continue
            centre2 = 2 * lo[i, :g] + siz[i, :g]
            under = by_top.get(int(lo[i, g]))
            ok = False
            if under is not None:
                under = under[under != i]
                ok = bool(np.any(np.all(2 * lo[under, :g] <= centre2, axis=1) & np.all(centre2 <= 2 * hi[under, :g], axis=1)))
            if not ok:
                errors.append(f"item {i} at {lo[i].tolist()} has no support under its centre of gravity")
    return errors


#: at most this many overlapping pairs are listed (a packing with every item at the origin has N**2 / 2)
MAX_LISTED_OVERLAPS = 1000


def _overlapping_pairs(lo: np.ndarray, hi: np.ndarray) -> list[tuple[int, int]]:
    """The pairs ``i < j`` of boxes ``[lo, hi)`` that intersect with positive volume, in lexicographic order
    (at most :data:`MAX_LISTED_OVERLAPS`).

    A sweep along the first axis: after sorting by ``lo[:, 0]``, box ``i`` can only meet the boxes that start
    before it ends, a short slice in a packing, so the check takes about ``N log N`` time for a feasible
    packing instead of the ``N**2 / 2`` pair tests of comparing every pair.
    """
    n = len(lo)
    order = np.argsort(lo[:, 0], kind="stable")
    lo_s, hi_s = lo[order], hi[order]
    ends = np.searchsorted(lo_s[:, 0], hi_s[:, 0], side="left")
    pairs: list[tuple[int, int]] = []
    for k in range(n):
        r = int(ends[k])
        if r <= k + 1:
            continue
        meet = np.all(lo_s[k] < hi_s[k + 1 : r], axis=1) & np.all(lo_s[k + 1 : r] < hi_s[k], axis=1)
        for m in np.flatnonzero(meet).tolist():
            a, b = int(order[k]), int(order[k + 1 + m])
            pairs.append((min(a, b), max(a, b)))
        if len(pairs) > 4 * MAX_LISTED_OVERLAPS:  # enough to list the first ones; the packing is infeasible anyway
            break
    return sorted(pairs)[:MAX_LISTED_OVERLAPS]

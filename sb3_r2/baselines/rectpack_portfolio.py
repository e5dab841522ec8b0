"""``--method rectpack``: a portfolio over the `rectpack <https://github.com/secnot/rectpack>`_ library (2D only).

rectpack packs rectangles into a fixed bin; it knows nothing of gravity or of the R2 objective. The
portfolio runs its MaxRects, Skyline and Guillotine algorithms (rotation allowed) with its sort orders
over a sweep of bin widths, and keeps the layout of least ``W + H`` that is feasible for the env:

1. *Bounds.* For a bin width ``W`` no packing is shorter than
   ``H_lb(W) = max(ceil(A / W), max_i h_i(W))`` (area ``A``; an item longer than ``W`` must stand on its
   short side), so ``LB = min_W W + H_lb(W)`` bounds every packing's cost from below. Widths are tried in
   increasing order of ``W + H_lb(W)``, and only while they can still beat the best layout.
2. *Bins.* At width ``W`` the bin height is ``best - W - 1``: any layout that fits improves on the best.
   The first bin is effectively a strip (the best starts as all items in a row on the floor); later
   bins are tight, which is where rectpack's fixed-bin algorithms shine.
3. *Gravity.* A layout that fits is settled: items are dropped in order of their bottom ``y``, each as
   low as it can go without overlap. If the settled layout breaks centre-of-gravity support, its
   mirror image upside down is settled and tried too; a layout failing both is rejected. Each new best
   is re-checked with :func:`~sb3_r2.envs.geometry.check_packing`.

Algorithm × sort combinations run in order of how often each packed generated instances perfectly in
a tight bin (measured on 120 instances of 10 to 50 items, side 10, seeds outside the test sets), so the
ideal is usually hit within the first few tries. The sweep stops at ``LB`` (``extra["optimal"]``) or
when ``opts.time_limit`` (default 2 s) runs out.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import rectpack

from sb3_r2.baselines import SolveOptions, SolveResult
from sb3_r2.envs.geometry import check_item_sides, check_packing, total_volume

__all__ = ["ALGORITHMS", "DEFAULT_TIME_LIMIT", "SORTS", "combinations", "settle", "solve"]

DEFAULT_TIME_LIMIT = 2.0

#: rectpack algorithms, best first (perfect packings in a tight 10x10 bin, summed over sort orders).
ALGORITHMS: tuple[type, ...] = (
    rectpack.SkylineMwfWm,
    rectpack.GuillotineBafMinas,
    rectpack.MaxRectsBssf,
    rectpack.GuillotineBssfSlas,
    rectpack.GuillotineBssfMinas,
    rectpack.GuillotineBssfSas,
    rectpack.GuillotineBssfLas,
    rectpack.GuillotineBafSlas,
    rectpack.GuillotineBlsfMinas,
    rectpack.MaxRectsBaf,
    rectpack.GuillotineBafSas,
    rectpack.GuillotineBssfLlas,
    rectpack.SkylineMwflWm,
    rectpack.GuillotineBlsfSlas,
    rectpack.GuillotineBssfMaxas,
    rectpack.SkylineBlWm,
    rectpack.GuillotineBafLas,
    rectpack.MaxRectsBl,
    rectpack.GuillotineBlsfSas,
    rectpack.GuillotineBafLlas,
    rectpack.GuillotineBafMaxas,
    rectpack.MaxRectsBlsf,
    rectpack.GuillotineBlsfMaxas,
    rectpack.SkylineMwf,
    rectpack.SkylineMwfl,
    rectpack.GuillotineBlsfLas,
    rectpack.GuillotineBlsfLlas,
    rectpack.SkylineBl,
)

#: rectpack sort orders, best first (same measurement).
SORTS: dict[str, object] = {
    "area": rectpack.SORT_AREA,
    "sside": rectpack.SORT_SSIDE,
    "lside": rectpack.SORT_LSIDE,
    "peri": rectpack.SORT_PERI,
    "diff": rectpack.SORT_DIFF,
    "none": rectpack.SORT_NONE,
    "ratio": rectpack.SORT_RATIO,
}


def combinations() -> list[tuple[type, str]]:
    """Every (algorithm, sort) pair, in the order the portfolio tries them.

    Ranks add up, so the best algorithms meet the best sorts first and no single weak sort or
    algorithm delays the rest.
    """
    pairs = list(itertools.product(enumerate(ALGORITHMS), enumerate(SORTS)))
    pairs.sort(key=lambda p: (p[0][0] + 4 * p[1][0], p[1][0]))
    return [(algo, sort) for (_, algo), (_, sort) in pairs]


def settle(positions: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Drop every item as low as it goes, in order of its bottom ``y``.

    The input must be overlap-free; the output is then overlap-free too (each item only rests on
    items dropped before it) and every item lies on the floor or on another item's top.

    :param positions: corners, shape ``(N, 2)``.
    :param sizes: rotated sizes, shape ``(N, 2)``.
    :return: settled corners, shape ``(N, 2)`` (same ``x``).
    """
    x0 = positions[:, 0]
    x1 = x0 + sizes[:, 0]
    out = positions.copy()
    top = np.zeros(len(positions), dtype=np.int64)
    done = np.zeros(len(positions), dtype=bool)
    for i in np.argsort(positions[:, 1], kind="stable"):
        below = done & (x0 < x1[i]) & (x0[i] < x1)
        out[i, 1] = top[below].max() if below.any() else 0
        top[i] = out[i, 1] + sizes[i, 1]
        done[i] = True
    return out


def _supported(positions: np.ndarray, sizes: np.ndarray) -> bool:
    """Centre-of-gravity support of every item (vectorised twin of the check in ``check_packing``)."""
    y = positions[:, 1]
    off = y > 0
    if not off.any():
        return True
    c2 = 2 * positions[off, 0] + sizes[off, 0]
    top = positions[:, 1] + sizes[:, 1]
    ok = (top[None, :] == y[off, None]) & (2 * positions[None, :, 0] <= c2[:, None])
    ok &= c2[:, None] <= 2 * (positions[None, :, 0] + sizes[None, :, 0])
    return bool(ok.any(axis=1).all())


def _pack(algo: type, sort: object, rects: list[tuple[int, int, int]], width: int, height: int):
    """Pack every rectangle into one ``width x height`` bin, or ``None`` if one does not fit."""
    b = algo(width, height, rot=True)
    for w, h, rid in sort(rects):
        if b.add_rect(w, h, rid) is None:
            return None
    n = len(rects)
    pos = np.empty((n, 2), dtype=np.int64)
    size = np.empty((n, 2), dtype=np.int64)
    for r in b:
        pos[r.rid] = (r.x, r.y)
        size[r.rid] = (r.width, r.height)
    return pos, size


def _feasible(pos: np.ndarray, size: np.ndarray, support: bool) -> np.ndarray | None:
    """Settled corners of the layout or of its upside-down mirror that satisfy support, else ``None``."""
    settled = settle(pos, size)
    if not support or _supported(settled, size):
        return settled
    flipped = pos.copy()
    flipped[:, 1] = (pos[:, 1] + size[:, 1]).max() - pos[:, 1] - size[:, 1]
    settled = settle(flipped, size)
    return settled if _supported(settled, size) else None


def _row(items: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All items lying on the floor side by side: always feasible, the starting best."""
    size = np.stack([items.max(axis=1), items.min(axis=1)], axis=1)
    pos = np.zeros_like(size)
    pos[1:, 0] = np.cumsum(size[:-1, 0])
    return pos, size


#: bin widths kept, best first (instances cut from small squares have far fewer; the time limit ends the
#: sweep long before this many are tried)
MAX_WIDTHS = 100_000
_WIDTH_CHUNK = 1_000_000


def _widths(lo: int, best: int, area: int, hi_max: int, lo_max: int) -> tuple[list[int], list[int]]:
    """Bin widths ``lo..best`` and their potentials ``W + H_lb(W)``, sorted by potential, then by how square
    the bin is, then by width; only the first :data:`MAX_WIDTHS`, computed in chunks, so that memory does not
    grow with the sides.

    ``H_lb(W)``: an item longer than the bin is wide must stand upright, so the tallest item is the longest
    one if it is longer than ``W``, else the one of longest short side.
    """
    keep_w = np.zeros(0, np.int64)
    keep_p = np.zeros(0, np.int64)
    keep_s = np.zeros(0, np.int64)
    for start in range(lo, best + 1, _WIDTH_CHUNK):
        w = np.arange(start, min(best + 1, start + _WIDTH_CHUNK), dtype=np.int64)
        h = np.maximum(-(-area // w), np.where(hi_max > w, hi_max, lo_max))
        keep_w = np.concatenate([keep_w, w])
        keep_p = np.concatenate([keep_p, w + h])
        keep_s = np.concatenate([keep_s, np.abs(w - h)])
        order = np.lexsort((keep_w, keep_s, keep_p))[:MAX_WIDTHS]
        keep_w, keep_p, keep_s = keep_w[order], keep_p[order], keep_s[order]
    return keep_w.tolist(), keep_p.tolist()


def solve(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """Best feasible layout found by the rectpack portfolio (see the module docstring).

    :param items: item dimensions, shape ``(N, 2)``.
    :param dim: must be 2.
    :param opts: ``time_limit`` (default 2 s) and ``support`` are read.
    :return: the packing; ``extra`` holds ``optimal`` (the cost meets the lower bound), ``algorithm``,
        ``sort`` and ``tries``.
    :raises ValueError: ``dim`` is not 2 (rectpack is a 2D library).
    """
    if dim != 2:
        raise ValueError(f"method 'rectpack' packs rectangles only (dim 2), got dim {dim}; use 'ep' or 'lego' for 3D")
    t0 = time.perf_counter()
    limit = DEFAULT_TIME_LIMIT if opts.time_limit is None else float(opts.time_limit)
    items = np.asarray(items, dtype=np.int64)
    check_item_sides(items)
    lo_side, hi_side = items.min(axis=1), items.max(axis=1)
    area = total_volume(items)

    best_pos, best_size = _row(items)
    best = int(best_size[:, 0].sum() + best_size[:, 1].max())
    source: tuple[str, str] = ("row", "none")

    widths, potential = _widths(int(lo_side.max()), best, area, int(hi_side.max()), int(lo_side.max()))
    lower = min(potential)

    rects = [(int(w), int(h), i) for i, (w, h) in enumerate(items)]
    tries = 0
    out_of_time = False
    for algo, sort_name in combinations():
        if best <= lower or out_of_time:
            break
        for width, pot in zip(widths, potential):
            if pot >= best:
                break  # widths are sorted by potential: none of the rest can improve either
            if time.perf_counter() - t0 > limit:
                out_of_time = True
                break
            tries += 1
            packed = _pack(algo, SORTS[sort_name], rects, width, best - width - 1)
            if packed is None:
                continue
            pos, size = packed
            settled = _feasible(pos, size, opts.support)
            if settled is None:
                continue
            cost = int((settled + size).max(axis=0).sum())
            if cost < best and not check_packing(items, settled, size, support=opts.support):
                best, best_pos, best_size, source = cost, settled, size, (algo.__name__, sort_name)
                if best <= lower:
                    break
    extra = {"optimal": bool(best <= lower), "algorithm": source[0], "sort": source[1], "tries": tries}
    return SolveResult(best_pos, best_size, extra)

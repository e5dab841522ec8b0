"""Incumbent polishing: a short ruin-and-recreate local search on a complete packing, ``--method r2``'s answer.

Ruin and recreate (Schrimpf, Schneider, Stamm-Wilbrandt and Dueck 2000, "Record breaking optimization results using
the ruin and recreate principle"), with the related-items removal of Shaw's large neighbourhood search (Shaw 1998,
"Using constraint programming and local search methods to solve vehicle routing problems"). Each iteration:

1. **ruin**: remove the items that touch one far face of the minimal bin (those that set the cost ``C`` along that
   axis; half the time the face that fewest items touch, else a random one) and the items nearest to one of them
   (Shaw's relatedness, by the distance between the items' centres), or, one iteration in three, a region alone: a
   random item and its nearest items. With the support rule, an item left
   without support under its centre of gravity is removed too, until every kept item stands;
2. **recreate**: re-place the removed items after the kept ones with a roll-out's greedy
   (:func:`sb3_r2.baselines.ep_rollout._complete_kernel`, the least bin cost first, or
   :func:`sb3_r2.baselines.contact_rollout._contact_kernel`, the contact merit among the cheapest), the items in
   ``ep``'s order (decreasing volume), in a random order, or by volume with noise;
3. **accept** the new packing when its bin cost is lower, or equal with a bounding box of lower volume, or equal in
   both (a neutral move: the search walks plateaus of equal cost, which it needs to empty a face item by item); the
   answer is the last accepted packing, so it is never worse than the one given, in cost and then in volume.

The greedies place every item legally (the env's overlap and support rules), so every packing of the search is
feasible. Every draw comes from one ``numpy`` generator seeded per call: the same packing, iterations and seed give
the same answer. :class:`IncumbentPolish` is the object ``R2Zero.solve(polish=...)`` takes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba as nb
import numpy as np

from sb3_r2.baselines.contact_rollout import _contact_kernel
from sb3_r2.baselines.ep_rollout import _complete_kernel
from sb3_r2.envs.geometry import bin_cost, ideal_cost, packing_cost, packing_reward, total_volume

__all__ = ["POLISH_MERITS", "IncumbentPolish", "polish_packing"]

#: the recreate greedies by name: the roll-out kernels ``kernel(todo, lo, hi, support) -> (corners, sizes)``
POLISH_MERITS = {"ep": _complete_kernel, "ep-contact": _contact_kernel}


@nb.njit(cache=True, nogil=True)
def _support_closure(lo, hi, remove):  # pragma: no cover - compiled
    """Add to ``remove`` every item off the floor whose centre of gravity no kept item holds (the rule of
    :func:`~sb3_r2.envs.verify.check_packing`), until each kept item stands."""
    n, d = lo.shape
    g = d - 1
    changed = True
    while changed:
        changed = False
        for i in range(n):
            if remove[i] or lo[i, g] == 0:
                continue
            held = False
            for j in range(n):
                if j == i or remove[j] or hi[j, g] != lo[i, g]:
                    continue
                inside = True
                for a in range(g):
                    c2 = lo[i, a] + hi[i, a]
                    if c2 < 2 * lo[j, a] or c2 > 2 * hi[j, a]:
                        inside = False
                        break
                if inside:
                    held = True
                    break
            if not held:
                remove[i] = True
                changed = True


def _key(lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    ext = hi.max(axis=0)
    return float(bin_cost(ext)), float(np.prod(ext.astype(np.float64)))


def polish_packing(
    items: np.ndarray,
    positions: np.ndarray,
    sizes: np.ndarray,
    *,
    iterations: int,
    support: bool = True,
    seed: int = 0,
    merits: Sequence[str] = ("ep", "ep-contact"),
) -> tuple[np.ndarray, np.ndarray, int]:
    """Polish a complete feasible packing by ``iterations`` rounds of ruin and recreate (see the module's docstring).

    :param items: item dimensions, shape ``(N, d)``, gravity along the last axis.
    :param positions: corners of the packing, shape ``(N, d)``.
    :param sizes: rotated sizes, shape ``(N, d)``.
    :param iterations: rounds of ruin and recreate (``0``: the packing as given); stops early at ``C = C*``.
    :param support: the support rule the packing obeys, kept by every packing of the search.
    :param seed: seed of the search's draws.
    :param merits: the recreate greedies drawn from, names of :data:`POLISH_MERITS`.
    :return: ``(positions, sizes, improvements)``: the polished packing (item rows as given), never of higher cost
        than the one given (nor of equal cost and larger bounding box), and how many rounds lowered the cost.
    :raises ValueError: a negative ``iterations`` or an unknown merit.
    """
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    unknown = [m for m in merits if m not in POLISH_MERITS]
    if unknown or not merits:
        raise ValueError(f"unknown polish merit {unknown[0] if unknown else None!r}; choose from {', '.join(POLISH_MERITS)}")
    kernels = [POLISH_MERITS[m] for m in merits]
    items = np.asarray(items, dtype=np.int64)
    lo = np.array(positions, dtype=np.int64)
    sz = np.array(sizes, dtype=np.int64)
    n, d = items.shape
    if n < 2 or iterations == 0:
        return lo, sz, 0
    ideal = ideal_cost(total_volume(items), d)  # C*, the env's own
    vol = np.prod(items, axis=1).astype(np.float64)
    longest = items.max(axis=1)
    rng = np.random.default_rng(seed)
    hi = lo + sz
    cur = _key(lo, hi)
    improved = 0
    for _ in range(int(iterations)):
        if cur[0] <= ideal:
            break
        ext = hi.max(axis=0)
        centre = (lo + hi).astype(np.float64)
        remove = np.zeros(n, np.bool_)
        region = rng.integers(3) == 0
        if region:
            anchor = int(rng.integers(n))
            k = int(rng.integers(2, max(3, n // 3) + 1))
        else:
            axis = int(rng.integers(d))
            if rng.integers(2) == 0:  # half the time the face with the fewest items: the nearest to being emptied
                axis = int(np.argmin((hi == ext).sum(axis=0)))
            face = np.flatnonzero(hi[:, axis] == ext[axis])
            remove[face] = True
            anchor = int(face[rng.integers(len(face))])
            k = int(rng.integers(0, max(1, n // 5) + 1))
        if k:
            dist = ((centre - centre[anchor]) ** 2).sum(axis=1)
            remove[np.argsort(dist, kind="stable")[:k]] = True
        if support:
            _support_closure(lo, hi, remove)
        kept = np.flatnonzero(~remove)
        todo = np.flatnonzero(remove)
        # the kept items bottom up, as a placement order would have put them (the greedy rebuilds its points from it)
        kept = kept[np.lexsort(tuple(lo[kept, a] for a in range(d)))]
        order = int(rng.integers(3))
        if order == 0:  # ep's first order: decreasing volume, then longest side
            todo = todo[np.lexsort((todo, -longest[todo], -vol[todo]))]
        elif order == 1:
            todo = rng.permutation(todo)
        else:
            todo = todo[np.argsort(-vol[todo] * rng.uniform(0.7, 1.3, len(todo)), kind="stable")]
        kernel = kernels[int(rng.integers(len(kernels)))]
        new_lo, new_sz = kernel(
            np.ascontiguousarray(items[todo]), np.ascontiguousarray(lo[kept]), np.ascontiguousarray(hi[kept]), bool(support)
        )
        trial_lo, trial_sz = lo.copy(), sz.copy()
        trial_lo[todo], trial_sz[todo] = new_lo, new_sz
        trial_hi = trial_lo + trial_sz
        key = _key(trial_lo, trial_hi)
        if key <= cur:
            improved += key[0] < cur[0]
            lo, sz, hi, cur = trial_lo, trial_sz, trial_hi, key
    return lo, sz, improved


class IncumbentPolish:
    """The polish of ``R2Zero.solve(polish=...)``: ``polish(items, positions, sizes) -> (C*/C, positions, sizes)`` of
    the packing :func:`polish_packing` finds in ``iterations`` rounds, the draws seeded by ``seed``, or ``None`` when
    its bin cost is not lower than the given packing's (the reward recomputed from the placements).

    :param iterations: rounds of ruin and recreate per answer.
    :param support: the support rule of the instances.
    :param seed: seed of the draws (the same for every answer, so an answer depends on its instance only).
    :param merits: the recreate greedies, names of :data:`POLISH_MERITS`.
    """

    def __init__(
        self, iterations: int, *, support: bool = True, seed: int = 0, merits: Sequence[str] = ("ep", "ep-contact")
    ) -> None:
        self.iterations, self.support, self.seed, self.merits = int(iterations), bool(support), int(seed), tuple(merits)

    def __call__(
        self, items: np.ndarray, positions: np.ndarray, sizes: np.ndarray
    ) -> tuple[float, np.ndarray, np.ndarray] | None:
        pos, size, _ = polish_packing(
            items, positions, sizes, iterations=self.iterations, support=self.support, seed=self.seed, merits=self.merits
        )
        if not packing_cost(pos, size) < packing_cost(positions, sizes):
            return None
        return packing_reward(items, pos, size), pos, size

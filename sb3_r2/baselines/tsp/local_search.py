"""Compiled tour kernels for the TSP search: 2-opt (Croes 1958) and nearest-neighbour completion of a partial tour.

:func:`two_opt_inplace` is first-improvement 2-opt, ``O(n^2)`` per pass; with ``fixed > 1`` it keeps the first
``fixed`` cities of the tour in place (only segments after them are reversed), so it improves a *completion* of a
search leaf's partial tour without changing the path the leaf stands for. :func:`complete_nearest` is the
nearest-neighbour roll-out policy: from the leaf's current city to the nearest unvisited one until none is left.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from sb3_r2.baselines.tsp import rotate_to_start

__all__ = ["complete_nearest", "polish", "tour_cost", "two_opt_inplace"]

#: a move must shorten the tour by more than this (in the instance's units) to be applied: no cycling on round-off
_EPS = 1e-12


@nb.njit(cache=True, nogil=True)
def two_opt_inplace(tour, dist, fixed):  # pragma: no cover - compiled
    """2-opt on ``tour`` (``(n,)`` int64, modified in place) until no move shortens it; positions ``< fixed`` stay.

    A move reverses ``tour[i+1 .. j]`` (``i >= fixed - 1``), replacing the edges ``(t[i], t[i+1])`` and
    ``(t[j], t[j+1])`` (``t[n] = t[0]``) by ``(t[i], t[j])`` and ``(t[i+1], t[j+1])``.

    :return: the number of moves applied.
    """
    n = tour.shape[0]
    moves = 0
    improved = True
    start = max(fixed - 1, 0)
    while improved:
        improved = False
        for i in range(start, n - 2):
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:  # both edges touch t[0]: not a move
                    continue
                a, b = tour[i], tour[i + 1]
                c, d = tour[j], tour[(j + 1) % n]
                delta = dist[a, c] + dist[b, d] - dist[a, b] - dist[c, d]
                if delta < -_EPS:
                    lo, hi = i + 1, j
                    while lo < hi:
                        tour[lo], tour[hi] = tour[hi], tour[lo]
                        lo += 1
                        hi -= 1
                    moves += 1
                    improved = True
    return moves


@nb.njit(cache=True, nogil=True)
def complete_nearest(prefix, t, visited, dist):  # pragma: no cover - compiled
    """The tour ``prefix[:t]`` completed by nearest neighbour from ``prefix[t - 1]`` (ties: the lowest index).

    :param prefix: ``(n,)`` int64, the first ``t`` entries the partial tour.
    :param visited: ``(n,)`` bool, the cities of the partial tour.
    :return: a new ``(n,)`` int64 tour.
    """
    n = prefix.shape[0]
    tour = prefix.copy()
    free = ~visited
    cur = tour[t - 1]
    for k in range(t, n):
        best, best_d = -1, np.inf
        for c in range(n):
            if free[c] and dist[cur, c] < best_d:
                best, best_d = c, dist[cur, c]
        tour[k] = best
        free[best] = False
        cur = best
    return tour


@nb.njit(cache=True, nogil=True)
def tour_cost(tour, dist):  # pragma: no cover - compiled
    """The closed tour's length from ``dist`` (the search's comparisons; written lengths are recomputed)."""
    n = tour.shape[0]
    s = 0.0
    for k in range(n):
        s += dist[tour[k], tour[(k + 1) % n]]
    return s


def polish(tour: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """A 2-optimal tour from ``tour`` (never longer), rotated to start at city 0, ``(n,)`` int64."""
    t = np.array(tour, dtype=np.int64)
    two_opt_inplace(t, np.ascontiguousarray(dist, dtype=np.float64), 1)
    return rotate_to_start(t)

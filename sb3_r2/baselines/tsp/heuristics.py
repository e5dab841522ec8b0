"""Construction heuristics and local search for the Euclidean TSP.

* ``nearest``: nearest neighbour from city 0 (Rosenkrantz, Stearns and Lewis 1977).
* ``insertion``: farthest insertion (Rosenkrantz et al. 1977; the variant Kool et al. 2019 report as the best
  insertion heuristic): the city farthest from the tour is inserted where it lengthens the tour least.
* ``2opt``: 2-opt local search (Croes 1958) from the nearest-neighbour tour, best improvement per city until no
  move shortens the tour.

Each reads distances from the coordinates as it needs them (:class:`~sb3_r2.envs.tsp.tours.CoordinateDistances`,
O(n) memory), and takes a distance matrix alike.
"""

from __future__ import annotations

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.tsp import TSPResult, rotate_to_start
from sb3_r2.envs.tsp.env import nearest_neighbour_tour
from sb3_r2.envs.tsp.tours import CoordinateDistances

__all__ = ["farthest_insertion", "solve_insertion", "solve_nearest", "solve_two_opt", "two_opt"]


def farthest_insertion(dist: np.ndarray | CoordinateDistances) -> np.ndarray:
    """The farthest-insertion tour (ties: the lowest index), rotated to start at city 0, ``(n,)`` int64."""
    n = len(dist)
    tour = [0, int(np.argmax(dist[0]))]
    free = np.ones(n, bool)
    free[tour] = False
    near = np.minimum(dist[0], dist[tour[1]])  # distance of every city to the tour
    while free.any():
        c = int(np.argmax(np.where(free, near, -1.0)))
        t = np.asarray(tour)
        nxt = np.roll(t, -1)
        cost = dist[t, c] + dist[c, nxt] - dist[t, nxt]
        pos = int(np.argmin(cost))
        tour.insert(pos + 1, c)
        free[c] = False
        near = np.minimum(near, dist[c])
    return rotate_to_start(tour)


def two_opt(tour: np.ndarray, dist: np.ndarray | CoordinateDistances, *, max_rounds: int = 1000) -> np.ndarray:
    """2-opt local search: for each edge ``(t[i], t[i+1])``, the reversal of ``t[i+1 .. j]`` that shortens the tour
    most is applied, until a round over all ``i`` finds none (or ``max_rounds``).

    :return: a 2-optimal tour from city 0, ``(n,)`` int64.
    """
    t = np.asarray(tour, dtype=np.int64).copy()
    n = len(t)
    for _ in range(max_rounds):
        improved = False
        for i in range(n - 2):
            a, b = t[i], t[i + 1]
            j = np.arange(i + 2, n)
            c, d = t[j], t[(j + 1) % n]
            delta = dist[a, c] + dist[b, d] - dist[a, b] - dist[c, d]
            if i == 0:
                delta[-1] = 0.0  # j = n - 1 with i = 0 shares city t[0]: not a 2-opt move
            k = int(np.argmin(delta))
            if delta[k] < -1e-12:
                jj = int(j[k])
                t[i + 1 : jj + 1] = t[i + 1 : jj + 1][::-1].copy()
                improved = True
        if not improved:
            break
    return rotate_to_start(t)


def solve_nearest(coords: np.ndarray, opts: SolveOptions) -> TSPResult:
    """Nearest neighbour from city 0."""
    return TSPResult(nearest_neighbour_tour(CoordinateDistances(coords)))


def solve_insertion(coords: np.ndarray, opts: SolveOptions) -> TSPResult:
    """Farthest insertion."""
    return TSPResult(farthest_insertion(CoordinateDistances(coords)))


def solve_two_opt(coords: np.ndarray, opts: SolveOptions) -> TSPResult:
    """2-opt from the nearest-neighbour tour."""
    dist = CoordinateDistances(coords)
    return TSPResult(two_opt(nearest_neighbour_tour(dist), dist))

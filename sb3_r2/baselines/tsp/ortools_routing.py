"""OR-Tools' routing solver on the TSP: path-cheapest-arc first solution, then guided local search (Voudouris and
Tsang 1999) until the time limit (the OR-Tools baseline of Kool et al. 2019, sec. 6).

Distances are rounded to integers after scaling the largest distance to :data:`DISTANCE_SCALE`; the returned tour's
length is recomputed in the instance's own units. Up to :data:`TABLE_CITIES` cities the arc costs are a table;
beyond, each is computed from the coordinates when OR-Tools asks (O(n) memory instead of O(n**2)).
"""

from __future__ import annotations

import math

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.tsp import TSPResult
from sb3_r2.envs.tsp.tours import CoordinateDistances

__all__ = ["DEFAULT_TIME_LIMIT", "DISTANCE_SCALE", "TABLE_CITIES", "solve"]

#: seconds of guided local search per instance when ``--time-limit`` is not given
DEFAULT_TIME_LIMIT = 1.0
#: the largest distance after scaling (integer arc costs: relative rounding error below 1e-7)
DISTANCE_SCALE = 10_000_000
#: most cities whose arc costs are held in a table (a million Python integers, about 40 MB)
TABLE_CITIES = 1000


def solve(coords: np.ndarray, opts: SolveOptions) -> TSPResult:
    """Guided local search for ``opts.time_limit`` seconds (default :data:`DEFAULT_TIME_LIMIT`)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    limit = DEFAULT_TIME_LIMIT if opts.time_limit is None else float(opts.time_limit)
    dist = CoordinateDistances(coords)
    n = len(coords)
    top = max(float(dist[i].max()) for i in range(n))
    factor = DISTANCE_SCALE / top if top > 0 else 1.0
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    if n <= TABLE_CITIES:
        arcs = [np.rint(dist[i] * factor).astype(np.int64).tolist() for i in range(n)]

        def arc(i: int, j: int) -> int:
            return arcs[manager.IndexToNode(i)][manager.IndexToNode(j)]

    else:
        xs, ys = dist.coords[:, 0].tolist(), dist.coords[:, 1].tolist()

        def arc(i: int, j: int) -> int:
            a, b = manager.IndexToNode(i), manager.IndexToNode(j)
            dx, dy = xs[a] - xs[b], ys[a] - ys[b]
            return round(math.sqrt(dx * dx + dy * dy) * factor)  # the table's value: both round half to even

    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitCallback(arc))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(max(1, int(round(limit * 1000))))
    sol = routing.SolveWithParameters(params)
    if sol is None:  # a short limit on a loaded machine can run out before the first solution: take that one alone
        first = pywrapcp.DefaultRoutingSearchParameters()
        first.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
        sol = routing.SolveWithParameters(first)
    if sol is None:  # cannot happen for a TSP (every tour is feasible); kept as a clear error
        raise RuntimeError("OR-Tools found no tour")
    tour, i = [], routing.Start(0)
    while not routing.IsEnd(i):
        tour.append(manager.IndexToNode(i))
        i = sol.Value(routing.NextVar(i))
    return TSPResult(np.asarray(tour, np.int64), extra={"time_limit": limit})

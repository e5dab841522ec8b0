"""The Euclidean travelling salesman problem, ``TSP-v0``: the second problem family (issue 17).

``gymnasium.make("sb3_r2:TSP-v0", n_cities=20)``; :class:`TSPEnv` implements the search protocol
(:mod:`sb3_r2.common.protocol`), so R2Zero trains and solves on it as on the bin-packing envs.
"""

from sb3_r2.envs.tsp.env import REWARDS, TSPEnv, make_instance, nearest_neighbour_tour
from sb3_r2.envs.tsp.features import ACTION_FEATURES, CITY_FEATURES
from sb3_r2.envs.tsp.instances import (
    TSPInstanceSet,
    TSPSolution,
    check_solution,
    load_tsp_instances,
    load_tsp_solutions,
    save_tsp_instances,
    save_tsp_solutions,
)
from sb3_r2.envs.tsp.state import TSPInstance, TSPState
from sb3_r2.envs.tsp.tours import (
    MAX_CITIES,
    MAX_COORDINATE,
    MIN_CITIES,
    check_coords,
    check_tour,
    distance_matrix,
    generate_coords,
    tour_length,
)

__all__ = [
    "ACTION_FEATURES",
    "CITY_FEATURES",
    "MAX_CITIES",
    "MAX_COORDINATE",
    "MIN_CITIES",
    "REWARDS",
    "TSPEnv",
    "TSPInstance",
    "TSPInstanceSet",
    "TSPSolution",
    "TSPState",
    "check_coords",
    "check_solution",
    "check_tour",
    "distance_matrix",
    "generate_coords",
    "load_tsp_instances",
    "load_tsp_solutions",
    "make_instance",
    "nearest_neighbour_tour",
    "save_tsp_instances",
    "save_tsp_solutions",
    "tour_length",
]

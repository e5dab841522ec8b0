"""TSP methods behind ``sb3-r2 solve --problem tsp --method NAME``.

Every method is a function ``solve(coords, opts) -> TSPResult`` (``coords (n, 2)``, ``opts`` the shared
:class:`~sb3_r2.baselines.SolveOptions`) registered in :data:`TSP_METHODS`, imported on first use. The tour it
returns is checked (a permutation of all cities from city 0) and its length recomputed before it is written
(:mod:`sb3_r2.baselines.tsp.runner`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_r2.search.options import R2_TSP_ROLLOUT_MIX, R2_TSP_SEARCH, R2_TSP_SIMULATIONS

__all__ = [
    "R2_TSP_ROLLOUT_MIX",
    "R2_TSP_SEARCH",
    "R2_TSP_SIMULATIONS",
    "R2_TSP_STARTS",
    "R2_TSP_TRANSFORMS",
    "TSPResult",
    "TSP_METHODS",
    "rotate_to_start",
]

# Defaults of ``sb3-r2 solve --problem tsp --method r2`` (:mod:`sb3_r2.baselines.tsp.multi_start`), chosen on a
# validation set of its own seed (docs/tsp.md, "Choosing the defaults"); each is recorded in the solutions header.
# The search's (simulations, roll-out mix, search kind) are decided with bin packing's in sb3_r2.search.options.
#: start cities searched per instance (POMO's multiple starts)
R2_TSP_STARTS = 4
#: symmetries of the unit square searched per start (POMO's x8 augmentation)
R2_TSP_TRANSFORMS = 8


@dataclass
class TSPResult:
    """A tour, ``(n,)`` int64 from city 0; ``extra`` goes into the solutions file (e.g. ``{"optimal": True}``)."""

    tour: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)


def rotate_to_start(tour: Any) -> np.ndarray:
    """The same cycle, rotated to start at city 0."""
    t = np.asarray(tour, dtype=np.int64)
    k = int(np.flatnonzero(t == 0)[0])
    return np.roll(t, -k)


#: method name -> ``"module:function"``
TSP_METHODS: dict[str, str] = {
    "nearest": "sb3_r2.baselines.tsp.heuristics:solve_nearest",
    "insertion": "sb3_r2.baselines.tsp.heuristics:solve_insertion",
    "2opt": "sb3_r2.baselines.tsp.heuristics:solve_two_opt",
    "ortools": "sb3_r2.baselines.tsp.ortools_routing:solve",
    "exact": "sb3_r2.baselines.tsp.exact:solve",
    "mcts": "sb3_r2.baselines.tsp.search:solve_mcts",
    "r2": "sb3_r2.baselines.tsp.search:solve_r2",
    "r2-net": "sb3_r2.baselines.tsp.search:solve_r2_net",
}

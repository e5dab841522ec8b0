"""Problem adapters: what the algorithm must not know about the problems it is trained and run on.

:mod:`sb3_r2.r2zero` plays any searchable env (:mod:`sb3_r2.common.protocol`) and imports no env module. What is
particular to a problem lives in its adapter, one module per problem: :mod:`sb3_r2.problems.binpack` (the R2 paper's
2D/3D bin packing, Laterre et al. 2018) and :mod:`sb3_r2.problems.tsp` (the travelling salesman problem). Each holds

- how a model's observation space tells its problem (:func:`space_problem` asks each in turn),
- how instance arrays become an env and its start states, with the model's width checks, and how each result gets
  the problem's answer (:func:`array_starts`: a packing's positions and sizes, a tour and its length),
- the network's greedy play of an instance, and for bin packing the replay of a packing's placements.

The adapters import the envs (inside their functions, so that importing the algorithm loads none); the envs never
import them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_r2.problems import binpack, tsp

__all__ = ["array_starts", "space_problem"]


def space_problem(observation_space: Any) -> dict[str, Any]:
    """``{"problem": "binpack", "dim": 2 or 3}``, ``{"problem": "tsp", "n_cities": K}`` or ``{"problem": None}``
    for a candidate-set observation space of neither family (read from its shapes)."""
    try:
        k, f = observation_space["actions"].shape
        items = observation_space["item_features"].shape
    except (KeyError, TypeError, ValueError, AttributeError):
        return {"problem": None}
    for adapter in (tsp, binpack):
        found = adapter.space_problem(int(k), int(f), tuple(items))
        if found is not None:
            return found
    return {"problem": None}


def array_starts(
    observation_space: Any, arrays: list[np.ndarray], *, support: bool, reward: str
) -> tuple[Any, list[Any], Callable[[Any, dict[str, Any]], None]]:
    """``(env, start states, finish)`` for instance arrays given to a model with ``observation_space``: coordinates
    ``(n, 2)`` for a TSP model, item sides ``(n, dim)`` otherwise; ``finish(env, result)`` replaces a result's
    ``"state"`` by the problem's answer.

    :param support: bin packing: the env's support rule.
    :param reward: TSP: the env's terminal reward (the model's: its ranked threshold is in those units).
    :raises ValueError: arrays this model cannot take (one line).
    """
    if space_problem(observation_space)["problem"] == "tsp":
        return tsp.array_starts(arrays, reward=reward)
    return binpack.array_starts(observation_space, arrays, support=support)

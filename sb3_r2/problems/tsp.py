"""The TSP adapter (:mod:`sb3_r2.problems`): a TSP model's observation space, coordinate arrays to
:class:`~sb3_r2.envs.tsp.TSPEnv` start states and their tours, and the network's greedy tour."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["array_starts", "greedy_returns", "greedy_tour", "space_problem"]


def space_problem(k: int, f: int, items: tuple[int, ...]) -> dict[str, Any] | None:
    """``{"problem": "tsp", "n_cities": k}`` when ``k`` candidates of ``f`` features and per-item features of shape
    ``items`` are the TSP env's (:data:`~sb3_r2.envs.tsp.features.ACTION_FEATURES`, one row per city of
    :data:`~sb3_r2.envs.tsp.features.CITY_FEATURES`), else ``None``."""
    from sb3_r2.envs.tsp.features import ACTION_FEATURES, CITY_FEATURES

    if f == len(ACTION_FEATURES) and items == (k, len(CITY_FEATURES)):
        return {"problem": "tsp", "n_cities": k}
    return None


def array_starts(arrays: list[np.ndarray], *, reward: str) -> tuple[Any, list[Any], Callable[[Any, dict], None]]:
    """``(env, start states, finish)`` for ``(n_i, 2)`` coordinate arrays; ``finish(env, result)`` replaces a
    result's ``"state"`` by ``"tour"`` and ``"length"``.

    :param reward: the env's terminal reward (the one the model was trained with: its ranked threshold is in those units).
    :raises ValueError: arrays that are not TSP instances (one line).
    """
    from sb3_r2.envs.tsp import TSPEnv, check_coords

    coords = [check_coords(np.asarray(c), f"instance {k}") for k, c in enumerate(arrays)]
    env = TSPEnv(n_cities=max(len(c) for c in coords), reward=reward)
    states = []
    for c in coords:
        env.reset(options={"coords": c})
        states.append(env.get_state())

    def finish(env: Any, res: dict[str, Any]) -> None:
        res.pop("state")
        res["tour"], res["length"] = res["info"]["tour"], res["info"]["length"]

    return env, states, finish


def greedy_tour(model: Any, coords: np.ndarray) -> tuple[np.ndarray, float]:
    """Play the network's masked argmax at every move of a TSP episode.

    :return: ``(tour (n,) int64 from city 0, length)``.
    """
    import torch as th  # here: the adapters' other functions need no torch

    from sb3_r2.envs.tsp import TSPEnv

    env = TSPEnv(n_cities=len(coords))
    obs, _ = env.reset(options={"coords": coords})
    policy = model.policy
    device = next(policy.net.parameters()).device
    item_key = getattr(policy, "item_key", None)  # an attention policy reads the cities too
    done, info = False, {}
    with th.no_grad():
        while not done:
            actions, mask = (th.as_tensor(obs[key][None], device=device) for key in ("actions", "action_mask"))
            cities = None if item_key is None else th.as_tensor(obs[item_key][None], device=device)
            logits, _ = policy.forward_candidates(actions, mask, cities)
            obs, _, done, _, info = env.step(int(logits[0].argmax()))
    return np.asarray(info["tour"], np.int64), float(info["length"])


def greedy_returns(model: Any, n_cities: int, n_games: int, *, seed: int) -> np.ndarray:
    """The returns (the model's env reward) of the network's greedy tours on ``n_games`` instances drawn as
    ``TSPEnv(n_cities).reset(seed=seed + k)`` draws them, ``(n_games,)`` float64."""
    from sb3_r2.common.random_state import torch_threads
    from sb3_r2.envs.tsp import TSPEnv

    env = TSPEnv(n_cities=n_cities, reward=getattr(model, "env_reward", "length"))
    out = np.empty(n_games)
    # the model's threads (1 by default): batch-1 forwards on torch's default thread pool spin on a shared machine
    # (1.6 against 0.05 CPU s per TSP-20 game of the attention policy, 2 threads against 1, load average about 18)
    with torch_threads(getattr(model, "n_threads", 1)):
        for k in range(n_games):
            env.reset(seed=seed + k)
            _, length = greedy_tour(model, env.coords.copy())
            out[k] = env._terminal_reward(env.get_state().inst, length)
    return out

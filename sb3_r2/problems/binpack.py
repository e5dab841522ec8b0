"""The bin-packing adapter (:mod:`sb3_r2.problems`): the R2 paper's 2D/3D single-bin packing (Laterre et al. 2018,
appendix A) as the algorithm meets it: a bin-packing model's observation space and width checks, item arrays to
:class:`~sb3_r2.envs.binpack.BinPackEnv` start states and their packings, the replay of a packing's placements, and
the network's greedy packing (appendix C's "network without MCTS")."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["array_starts", "check_dim", "greedy_packing", "is_binpack_env", "replay_actions", "space_problem"]


def space_problem(k: int, f: int, items: tuple[int, ...]) -> dict[str, Any] | None:
    """``{"problem": "binpack", "dim": dim}`` when candidates of ``f = 3 dim + 4`` features and per-item features
    of ``3 dim + 2`` are the bin-packing env's (:mod:`sb3_r2.envs.binpack`), else ``None``."""
    for dim in (2, 3):
        if f == 3 * dim + 4 and len(items) == 2 and items[1] == 3 * dim + 2:
            return {"problem": "binpack", "dim": dim}
    return None


def check_dim(observation_space: Any, dim: int, what: str) -> None:
    """Refuse a bin-packing model (``what``, for the message) whose candidates are not ``dim``-D ones (``3 dim + 4``
    features).

    :raises ValueError: one line naming both dimensions.
    """
    f = observation_space["actions"].shape[1]
    if f != 3 * dim + 4:
        raise ValueError(f"{what} is for {(f - 4) // 3}D instances, not {dim}D")


def is_binpack_env(env: Any) -> bool:
    """Whether ``env`` (unwrapped) is a :class:`~sb3_r2.envs.binpack.BinPackEnv`."""
    from sb3_r2.envs.binpack import BinPackEnv  # here: the metadata of another problem's env needs no bin packing

    return isinstance(env, BinPackEnv)


def array_starts(
    observation_space: Any, item_sets: list[np.ndarray], *, support: bool
) -> tuple[Any, list[Any], Callable[[Any, dict], None]]:
    """``(env, start states, finish)`` for ``(n_i, dim)`` item arrays given to a model with ``observation_space``;
    ``finish(env, result)`` replaces a result's ``"state"`` by its packing's ``"positions"`` and ``"sizes"``.

    The env never prunes harder than its default for the largest set: a 10-item model's ``K`` would cut large sets.

    :param support: the env's support rule.
    :raises ValueError: a model not trained on bin packing, or on another dimension (one line).
    """
    from sb3_r2.envs.binpack import BinPackEnv, default_max_candidates

    dim = item_sets[0].shape[1]
    k, f = observation_space["actions"].shape
    if "item_features" not in observation_space.spaces or f not in (10, 13):  # 3 * dim + 4, dim 2 or 3
        raise ValueError(
            "solve(items) builds a bin-packing env, but this model was not trained on bin packing: pass an env "
            "of its own task, reset to the instance, instead (model.solve(env))"
        )
    if f != 3 * dim + 4:
        raise ValueError(f"this model was trained on {(f - 4) // 3}D instances, got {dim}D items")
    n_items = max(len(x) for x in item_sets)
    env = BinPackEnv.sized_for(dim, n_items, support=support, max_candidates=max(k, default_max_candidates(dim, n_items)))
    states = []
    for items in item_sets:
        env.reset(options={"items": items})
        states.append(env.get_state())

    def finish(env: Any, res: dict[str, Any]) -> None:
        state = res.pop("state")
        if state is not None:  # a roll-out answer carries its packing
            env.set_state(state)
            res["positions"], res["sizes"] = env.packing()

    return env, states, finish


def replay_actions(env: Any, start: Any, final: Any) -> list[int] | None:
    """The env actions that lead from state ``start`` to the complete state ``final`` of a
    :class:`~sb3_r2.envs.binpack.BinPackEnv` (its placements, step by step, among each state's candidates).

    :return: the actions, or ``None`` when a placement is not a candidate of the env (not a path of this env);
        ``env`` is left at the last state reached.
    """
    env.set_state(start)
    inst = final.inst
    steps = np.argsort(np.where(final.order < 0, len(final.order), final.order), kind="stable")
    actions: list[int] = []
    for it in steps[start.t : final.t]:
        s = env.get_state()
        hit = np.flatnonzero(
            (inst.o_item[s.cand_row] == it)
            & np.all(inst.o_size[s.cand_row] == final.size[it], axis=1)
            & np.all(s.cand_pos == final.pos[it], axis=1)
        )
        if not len(hit):
            return None
        env.step(int(hit[0]))
        actions.append(int(hit[0]))
    return actions


def greedy_packing(model: Any, items: np.ndarray, dim: int, *, support: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Play the network's masked argmax at every move.

    The network reads any number of candidates, so the env keeps its own default candidate cap for
    ``len(items)`` (not the model's ``K``).

    :return: ``(positions, sizes, reward)``.
    """
    import torch as th  # here: the adapters' other functions need no torch

    from sb3_r2.common.episodes import play
    from sb3_r2.envs.binpack import BinPackEnv

    items = np.asarray(items)
    env = BinPackEnv.sized_for(dim, len(items), support=support)
    policy = model.policy
    device = next(policy.net.parameters()).device
    key = getattr(policy, "item_key", None)

    @th.no_grad()
    def choose(obs: dict[str, np.ndarray]) -> int:
        m = int(obs["action_mask"].sum())  # the env packs the legal candidates first
        actions = th.as_tensor(obs["actions"][None, :m], device=device)
        items = None if key is None else th.as_tensor(obs[key][None], device=device)
        logits, _ = policy.forward_candidates(actions, th.ones((1, m), dtype=th.bool, device=device), items)
        return int(logits[0].argmax())

    with th.no_grad():
        return play(env, items, choose)

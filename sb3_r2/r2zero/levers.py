"""Search-side levers of :meth:`R2Zero.solve <sb3_r2.r2zero.solving.R2ZeroSolving.solve>` (issue 16), each off by default:

* **incumbent** (Schadd et al. 2008, single-player MCTS): the answer is the best complete solution the search reached
  anywhere in its trees (:meth:`~sb3_r2.search.mcts.BatchedMCTS.take_incumbent`), or, with roll-outs, the best
  roll-out completion, when it beats the played path; ties keep the played path.
* **roll-out mixing** (Silver et al. 2016): leaf values ``(1 - lambda) v + lambda z`` with a roll-out policy passed in
  (:mod:`sb3_r2.search.leaf_mixing`; bin packing's are :mod:`sb3_r2.baselines.rollouts`).

This module turns a finished :class:`~sb3_r2.search.game_driver.GameRecord` into the answer, and recovers the action
path of an incumbent found in a tree by replaying its placements in the env.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_r2.search.game_driver import GameRecord

__all__ = ["answer", "replay_actions"]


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


def answer(game: GameRecord, *, env: Any, start: Any, rollout: Any = None) -> dict[str, Any]:
    """The solve result of one game: the played path, or the better incumbent when one was tracked.

    :param game: the finished game (``game.incumbent`` set when the search tracked one).
    :param env: the env the game was played in (used to replay an incumbent and read its packing).
    :param start: the game's start state.
    :param rollout: the roll-out policy whose best completions compete (``best_for(instance)``), or ``None``.
    :return: ``{"reward", "actions", "info", "state", "source"}``; ``source`` is ``"played"``, ``"tree"`` or
        ``"rollout"``. A roll-out answer has ``state`` ``None`` and ``"positions"``/``"sizes"`` instead, and its
        ``actions`` are ``None`` (a roll-out's moves need not be env candidates).
    """
    best: dict[str, Any] = {
        "reward": game.episode_return, "actions": game.moves, "info": game.info, "state": game.state, "source": "played"
    }  # fmt: skip
    inc = game.incumbent
    if inc is not None and inc[0] > best["reward"]:
        actions = replay_actions(env, start, inc[1]) if hasattr(inc[1], "inst") else None
        env.set_state(inc[1])
        info = env.episode_summary() if hasattr(env, "episode_summary") else {"reward": inc[0]}
        best = {"reward": inc[0], "actions": actions, "info": info, "state": inc[1], "source": "tree"}
    best_for = getattr(rollout, "best_for", None)
    found = None if best_for is None or not hasattr(start, "inst") else best_for(start.inst)
    if found is not None and found[0] > best["reward"]:
        reward, pos, size = found
        info = {"reward": reward, "is_success": bool(abs(reward - 1.0) < 1e-9)}
        best = {"reward": reward, "actions": None, "info": info, "state": None, "source": "rollout"}
        best["positions"], best["sizes"] = pos.copy(), size.copy()
    return best

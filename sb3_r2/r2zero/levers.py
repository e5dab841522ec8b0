"""Search-side levers of :meth:`R2Zero.solve <sb3_r2.r2zero.solving.R2ZeroSolving.solve>` (issue 16), each off by default:

* **incumbent** (Schadd et al. 2008, single-player MCTS): the answer is the best complete solution the search reached
  anywhere in its trees (:meth:`~sb3_r2.search.mcts.BatchedMCTS.take_incumbent`), or, with roll-outs, the best
  roll-out completion, when it beats the played path; ties keep the played path.
* **roll-out mixing** (Silver et al. 2016): leaf values ``(1 - lambda) v + lambda z`` with a roll-out policy passed in
  (:mod:`sb3_r2.search.leaf_mixing`; bin packing's are :mod:`sb3_r2.baselines.rollouts`).

This module turns a finished :class:`~sb3_r2.search.game_driver.GameRecord` into the answer, with the action path of an
incumbent found in a tree recovered by replaying its placements in the env (the bin-packing adapter's
:func:`~sb3_r2.problems.binpack.replay_actions`).
"""

from __future__ import annotations

from typing import Any

from sb3_r2.problems.binpack import replay_actions
from sb3_r2.search.game_driver import GameRecord

__all__ = ["answer", "replay_actions"]


def answer(game: GameRecord, *, env: Any, start: Any, rollout: Any = None, polish: Any = None) -> dict[str, Any]:
    """The solve result of one game: the played path, or the better incumbent when one was tracked.

    :param game: the finished game (``game.incumbent`` set when the search tracked one).
    :param env: the env the game was played in (used to replay an incumbent and read its packing).
    :param start: the game's start state.
    :param rollout: the roll-out policy whose best completions compete (``best_for(instance)``), or ``None``.
    :param polish: a local search on the answer's packing (bin packing), ``polish(items, positions, sizes) -> (reward,
        positions, sizes)`` of a better packing or ``None``, or no polish (``None``); a packing it finds replaces the
        answer when its reward is higher.
    :return: ``{"reward", "actions", "info", "state", "source"}``; ``source`` is ``"played"``, ``"tree"`` or
        ``"rollout"``. A roll-out answer has ``state`` ``None`` and ``"positions"``/``"sizes"`` instead, and its
        ``actions`` are ``None`` (a roll-out's moves need not be env candidates); so has a polished one, which says
        ``"polished": True`` (with ``polish``, ``"polished"`` is always there).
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
    if polish is not None and hasattr(start, "inst"):
        best = _polished(best, polish, env, start.inst.items)
    return best


def _polished(best: dict[str, Any], polish: Any, env: Any, items: Any) -> dict[str, Any]:
    """``best`` replaced by ``polish``'s packing of it when it found a better one, and ``"polished"`` saying which."""
    if best["state"] is not None:
        env.set_state(best["state"])
        pos, size = env.packing()
    else:
        pos, size = best["positions"], best["sizes"]
    found = polish(items, pos, size)
    if found is None or not found[0] > best["reward"]:
        return {**best, "polished": False}
    reward, new_pos, new_size = found
    info = {"reward": reward, "is_success": bool(abs(reward - 1.0) < 1e-9)}
    out = {"reward": reward, "actions": None, "info": info, "state": None, "source": best["source"], "polished": True}
    out["positions"], out["sizes"] = new_pos.copy(), new_size.copy()
    return out

"""Leaf values mixed from the network and a roll-out: AlphaGo's ``V(s_L) = (1 - lambda) v(s_L) + lambda z_L``
(Silver et al. 2016, "Mastering the game of Go with deep neural networks and tree search", eq. in sec. "Searching
with policy and value networks"), for :class:`~sb3_r2.search.mcts.BatchedMCTS`.

``z_L`` is the outcome of one roll-out from the leaf, put on the scale the tree stores by the search's own
terminal-value function (R2: the ranked reward of the roll-out's final return against the current threshold, as a
terminal node reached in the tree would be valued). The priors stay the network's.

A roll-out policy is an object that satisfies :class:`Rollout`, built by the caller that knows the problem and passed
in (bin packing: :func:`sb3_r2.baselines.rollouts.make_rollout`), so the search imports no heuristic. A search that
mixes roll-outs is built complete, ``make_search(..., rollout=rollout, rollout_mix=lam)``
(:func:`sb3_r2.search.mcts.make_search` wraps the network's evaluator with :func:`mixed_evaluator`), and, for the
incumbent answer, ``rollout.best_for(instance)`` gives the best completion the roll-outs reached.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from sb3_r2.search.simulators import LeafEvaluator, TerminalValue

__all__ = ["Rollout", "check_mix", "mixed_evaluator"]


class Rollout(Protocol):
    """A roll-out policy: complete every leaf of a wave once (all of them in one call).

    ``rollout(states, returns)`` takes the leaves' states and their returns so far ``(n,)`` and gives the final
    returns ``(n,)`` of their completions. A policy that keeps its completions (every bin-packing roll-out does) also
    offers ``best_for(instance) -> (reward, positions, sizes) | None``, its best completion of that instance, an
    incumbent candidate (:func:`sb3_r2.r2zero.levers.answer` reads it when present).
    """

    def __call__(self, states: list[Any], returns: np.ndarray) -> np.ndarray: ...


def check_mix(value: Any, name: str = "rollout_mix") -> float:
    """``lambda`` as a float in ``[0, 1]``, or a one-line ``ValueError``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not 0 <= value <= 1:
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    return float(value)


def mixed_evaluator(
    evaluate: LeafEvaluator, rollout: Rollout, terminal_value: TerminalValue, rollout_mix: float
) -> LeafEvaluator:
    """A leaf evaluator whose values are ``(1 - rollout_mix) * v_net + rollout_mix * terminal_value(rollout final return)``.

    :param evaluate: the network's evaluator (priors ``(n, K)`` and values ``(n,)``).
    :param rollout: a :class:`Rollout` (or any function of its call signature): completes every leaf once.
    :param terminal_value: the search's terminal-value function, read at every call (R2's threshold may move).
    :param rollout_mix: ``lambda`` in ``[0, 1]``; ``0`` returns ``evaluate`` itself (no roll-outs at all), ``1`` uses the
        roll-out values alone (the network still gives the priors).
    """
    rollout_mix = check_mix(rollout_mix)
    if rollout_mix == 0.0:
        return evaluate

    def mixed(obs: list[Any], states: list[Any], returns: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        priors, v = evaluate(obs, states, returns, masks)
        z = np.asarray(terminal_value(np.asarray(rollout(states, np.asarray(returns, np.float64)))), np.float64)
        if rollout_mix == 1.0:
            return priors, z
        return priors, (1.0 - rollout_mix) * np.asarray(v, np.float64) + rollout_mix * z

    return mixed

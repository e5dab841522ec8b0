"""The search's leaf evaluator from a policy network: what self-play, inference and the self-play workers search with.

A policy here is anything with :meth:`~sb3_r2.r2zero.policies.SetPolicy.evaluate_numpy` (priors and values of a
numpy batch of candidate sets) and :attr:`~sb3_r2.r2zero.policies.SetPolicy.item_key` (the per-item observation key
it also reads, or ``None``), as AlphaZero's search asks its network for ``(p, v)`` at every leaf.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_r2.search.simulators import LeafEvaluator

__all__ = ["network_evaluator"]


def network_evaluator(policy: Any) -> LeafEvaluator:
    """The leaf evaluator ``(observations, states, returns, masks) -> (priors, values)`` of ``policy``'s network.

    The leaves' candidate features (and the policy's item features) are stacked into one batch, one network call
    for all the leaves of a simulation wave; a single leaf is passed as a view, without a copy.
    """
    key = policy.item_key

    def evaluate(obs: list[Any], states: list[Any], returns: np.ndarray, masks: np.ndarray):
        # one tree (solve, a single game) evaluates one leaf per call: a view, not np.stack's copy
        actions = obs[0]["actions"][None] if len(obs) == 1 else np.stack([o["actions"] for o in obs])
        if key is None:
            return policy.evaluate_numpy(actions, masks)
        items = obs[0][key][None] if len(obs) == 1 else np.stack([o[key] for o in obs])
        return policy.evaluate_numpy(actions, masks, items)

    return evaluate

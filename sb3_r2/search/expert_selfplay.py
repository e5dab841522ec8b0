"""The leaf evaluator of expert self-play (expert iteration, Anthony et al. 2017): the self-play search mixes
extreme-point greedy roll-outs into its leaf values, AlphaGo's ``(1 - lambda) v + lambda z`` (Silver et al. 2016), as
``R2Zero.solve(rollout_mix=...)`` does. The one place self-play (in-process and on Ray workers) builds it from
:mod:`sb3_r2.search.leaf_mixing`; the roll-out is passed in by the caller that knows the problem.
"""

from __future__ import annotations

from typing import Any

from sb3_r2.search.leaf_mixing import mixed_evaluator

__all__ = ["expert_evaluator"]


def expert_evaluator(evaluate: Any, rollout: Any, terminal_value: Any, mix: float) -> tuple[Any, Any]:
    """``evaluate`` with one roll-out per leaf mixed in with weight ``mix``, the roll-out's final return valued by
    ``terminal_value`` (R2: ranked against the current threshold).

    :param rollout: a :class:`~sb3_r2.search.leaf_mixing.Rollout` (bin packing:
        ``sb3_r2.baselines.rollouts.make_rollout("ep", dim)``); unused when ``mix`` is 0.
    :return: ``(evaluator, rollout)``; ``(evaluate, None)`` when ``mix`` is 0 (no roll-outs at all).
    :raises ValueError: ``mix > 0`` without a roll-out.
    """
    if mix == 0:
        return evaluate, None
    if rollout is None:
        raise ValueError("expert self-play (selfplay_rollout_mix > 0) needs a roll-out policy")
    return mixed_evaluator(evaluate, rollout, terminal_value, mix), rollout

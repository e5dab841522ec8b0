"""R2Zero's search plumbing: the network evaluator, the terminal values (eq. 2) and the search it builds.

A mixin of :class:`~sb3_r2.r2zero.R2Zero`, shared by self-play (:mod:`sb3_r2.r2zero.r2zero`) and inference
(:mod:`sb3_r2.r2zero.solving`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_r2.search.leaf_mixing import Rollout
from sb3_r2.search.mcts import BatchedMCTS, make_search, ranked_values
from sb3_r2.search.simulators import TerminalValue, network_evaluator

__all__ = ["R2ZeroSearchPlumbing"]


class R2ZeroSearchPlumbing:
    """The search the model's self-play and :meth:`solve` run (reads the model's settings, policy and buffer)."""

    policy: Any
    reward_buffer: Any
    action_space: Any
    _rng: Any

    def _terminal_value(self, returns: np.ndarray) -> np.ndarray:
        """Value of terminal search nodes: eq. 2 against the buffer's *current* threshold (ties: 0).

        Read at every call, never cached. With an empty buffer (the first games) a terminal is worth 0.
        """
        if self.reward_buffer.percentile is None:
            return np.asarray(returns, dtype=np.float64).copy()
        if len(self.reward_buffer) == 0:
            return np.zeros(np.shape(returns))
        return ranked_values(returns, threshold=self.reward_buffer.threshold(), max_reward=self.reward_buffer.max_reward)

    def _network_evaluator(self):
        return network_evaluator(self.policy)

    def _make_search(
        self,
        simulator: Any,
        n_trees: int,
        *,
        c_puct: float | None = None,
        search: str | None = None,
        max_considered_actions: int | None = None,
        track_incumbent: bool = False,
        rollout: Rollout | None = None,
        rollout_mix: float = 0.0,
        terminal_value: TerminalValue | None = None,
    ) -> BatchedMCTS:
        """The model's search over ``n_trees`` trees, complete (:func:`~sb3_r2.search.mcts.make_search`); ``None``
        arguments take the model's settings, ``rollout``/``rollout_mix`` mix roll-outs into the network's values, and
        ``terminal_value`` replaces the ranked reward's (:meth:`_terminal_value`) on terminal nodes and roll-outs."""
        return make_search(
            simulator,
            self._network_evaluator(),
            self._terminal_value if terminal_value is None else terminal_value,
            kind=self.search if search is None else search,
            n_trees=n_trees,
            # the simulator's K, which may exceed the model's: the set network scores any number of candidates
            n_actions=int(getattr(getattr(simulator, "action_space", None), "n", self.action_space.n)),
            c_puct=self.c_puct if c_puct is None else c_puct,
            dirichlet_alpha=self.dirichlet_alpha,
            dirichlet_fraction=self.dirichlet_fraction,
            max_considered_actions=self.max_considered_actions if max_considered_actions is None else max_considered_actions,
            gumbel_scale=self.gumbel_scale,
            rng=self._rng,
            track_incumbent=track_incumbent,
            rollout=rollout,
            rollout_mix=rollout_mix,
        )

"""What every roll-out policy of ``--method r2``'s leaf-value mixing shares: complete a batch of search leaves (states
of :class:`~sb3_r2.envs.binpack.BinPackEnv`) to packings, score them as the env does, and keep each instance's best
completion as a candidate for the incumbent answer.

A roll-out is an object built by the caller that knows the problem (:func:`sb3_r2.baselines.rollouts.make_rollout`) and
handed to the search (:func:`sb3_r2.search.leaf_mixing.mixed_evaluator`, ``R2Zero.solve(rollout=...)``). It satisfies
:class:`sb3_r2.search.leaf_mixing.Rollout`: ``rollout(states, returns) -> final returns`` and ``best_for(instance)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_r2.envs.geometry import bin_cost, from_internal

__all__ = ["CompletionRollout"]


class CompletionRollout:
    """A roll-out policy defined by one completion: :meth:`complete` turns a partial packing into a complete one.

    Called as ``rollout(states, returns) -> final returns (n,)``: the leaf's return so far plus the completion's
    reward ``C*/C``. The best completion of each instance (by its ``C*/C``, the first one on ties) is kept in
    :attr:`best`, keyed by the instance record's ``id`` (the record itself is held, so the id stays unique).
    Subclasses implement :meth:`complete`; they may refuse a dimension in ``__init__``.

    :param dim: the env's dimension (2 or 3); states are in internal 3D coordinates.
    :param support: enforce centre-of-gravity support (the env's setting).
    """

    #: the roll-out's name in :data:`sb3_r2.baselines.rollouts.ROLLOUT_FACTORIES`
    name = ""

    def __init__(self, dim: int, *, support: bool = True) -> None:
        self.dim, self.support = int(dim), bool(support)
        self.best: dict[int, tuple[float, Any, np.ndarray, np.ndarray]] = {}
        self.n_rollouts = 0

    def complete(self, items: np.ndarray, pos: np.ndarray, size: np.ndarray, placed: np.ndarray):
        """``(positions, sizes)`` of a complete feasible packing that keeps the placed items where they are.

        :param items: item dimensions, shape ``(N, d)``, gravity along the last axis.
        :param pos: corners of the placed items, shape ``(N, d)`` (rows of unplaced items are ignored).
        :param size: rotated sizes of the placed items, shape ``(N, d)``.
        :param placed: the placed items in their placement order, shape ``(P,)`` int.
        """
        raise NotImplementedError

    def complete_state(self, st: Any) -> tuple[float, np.ndarray, np.ndarray]:
        """``(C*/C, positions, sizes)`` of the completion of the env state ``st`` (the env's own ``C*`` and cost rule,
        as ``packing_reward``, so a completion scores as the env would score it)."""
        inst = st.inst
        placed = np.flatnonzero(st.placed)
        placed = placed[np.argsort(st.order[placed], kind="stable")]
        p, s = self.complete(inst.items, from_internal(st.pos, self.dim), from_internal(st.size, self.dim), placed)
        return float(inst.ideal_cost / float(bin_cost((p + s).max(axis=0)))), p, s

    def __call__(self, states: list[Any], returns: np.ndarray) -> np.ndarray:
        final = np.empty(len(states))
        for k, st in enumerate(states):
            inst = st.inst
            reward, p, s = self.complete_state(st)
            final[k] = float(returns[k]) + reward
            key = id(inst)
            best = self.best.get(key)
            if best is None or best[1] is not inst or reward > best[0]:
                self.best[key] = (reward, inst, p, s)
        self.n_rollouts += len(states)
        return final

    def best_for(self, inst: Any) -> tuple[float, np.ndarray, np.ndarray] | None:
        """The best completion seen for the instance record ``inst``: ``(C*/C, positions, sizes)``, or ``None``."""
        best = self.best.get(id(inst))
        if best is None or best[1] is not inst:
            return None
        return best[0], best[2], best[3]

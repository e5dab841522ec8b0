"""The array storage of :class:`~sb3_r2.search.mcts.BatchedMCTS`'s ``B`` trees, and its upkeep.

Storage is array based, like mctx: node ``i`` of tree ``b`` has ``visits[b, i]``, ``value_sum[b, i]``,
``raw_value[b, i]`` (its evaluation), ``terminal[b, i]``, ``returns[b, i]`` (the MDP return accumulated from
the start of the game) and, per action ``a`` of ``K``, ``prior[b, i, a]`` (``-1`` where ``a`` is illegal) and
``children[b, i, a]`` (``-1`` until expanded). An expanded node counts its own evaluation as one visit, so
``visits = 1 + sum(children visits)``. Env states (opaque, immutable snapshots of the search protocol,
:mod:`sb3_r2.common.protocol`) are kept in one Python list per tree.

:class:`TreeStorage` (mixed into ``BatchedMCTS``, which allocates the arrays) grows them, clears a tree, writes
evaluated nodes and re-roots a tree on the chosen child (tree reuse).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["TreeStorage"]


class TreeStorage:
    """Node arrays of ``n_trees`` trees of ``n_actions`` actions each, ``(B, C)`` and ``(B, C, K)``."""

    n_trees: int
    n_actions: int
    visits: np.ndarray  # (B, C) int32
    value_sum: np.ndarray  # (B, C) float64
    raw_value: np.ndarray  # (B, C) float64
    terminal: np.ndarray  # (B, C) bool
    returns: np.ndarray  # (B, C) float64
    prior: np.ndarray  # (B, C, K) float32, -1 = illegal
    children: np.ndarray  # (B, C, K) int32, -1 = not expanded
    n_nodes: np.ndarray  # (B,) int64
    states: list[list[Any]]  # per tree, per node: the simulator state

    @property
    def capacity(self) -> int:
        return self.visits.shape[1]

    def _grow(self, need: int) -> None:
        c = self.capacity
        while c < need:
            c *= 2
        extra = c - self.capacity
        b, k = self.n_trees, self.n_actions
        self.visits = np.concatenate([self.visits, np.zeros((b, extra), np.int32)], axis=1)
        self.value_sum = np.concatenate([self.value_sum, np.zeros((b, extra))], axis=1)
        self.raw_value = np.concatenate([self.raw_value, np.zeros((b, extra))], axis=1)
        self.terminal = np.concatenate([self.terminal, np.zeros((b, extra), bool)], axis=1)
        self.returns = np.concatenate([self.returns, np.zeros((b, extra))], axis=1)
        self.prior = np.concatenate([self.prior, np.full((b, extra, k), -1.0, np.float32)], axis=1)
        self.children = np.concatenate([self.children, np.full((b, extra, k), -1, np.int32)], axis=1)

    def clear(self, tree: int) -> None:
        """Empty tree ``tree``."""
        n = int(self.n_nodes[tree])
        self.children[tree, :n] = -1
        self.visits[tree, :n] = 0
        self.value_sum[tree, :n] = 0.0
        self.terminal[tree, :n] = False
        self.n_nodes[tree] = 0
        self.states[tree] = []

    def _store_eval(self, trees: np.ndarray, nodes: np.ndarray, masks: np.ndarray, priors: np.ndarray, values) -> None:
        p = np.where(masks, np.asarray(priors, dtype=np.float64), 0.0)
        total = p.sum(axis=1, keepdims=True)
        uniform = masks / np.maximum(masks.sum(axis=1, keepdims=True), 1)
        p = np.where(total > 0, p / np.where(total > 0, total, 1.0), uniform)
        self.prior[trees, nodes] = np.where(masks, p, -1.0)
        self.visits[trees, nodes] = 1
        self.value_sum[trees, nodes] = np.asarray(values, dtype=np.float64)
        self.raw_value[trees, nodes] = self.value_sum[trees, nodes]

    def _store_one(self, b: int, node: int, mask: np.ndarray, priors: np.ndarray, value: float) -> None:
        """:meth:`_store_eval` of one ``(1, K)`` row with basic indexing (the same arithmetic, so the same floats),
        leaving the node at 0 visits for the backup."""
        p = np.where(mask, np.asarray(priors, dtype=np.float64), 0.0)
        total = p.sum(axis=1, keepdims=True)
        if total[0, 0] > 0:
            p = p / total
        else:
            p = mask / np.maximum(mask.sum(axis=1, keepdims=True), 1)
        self.prior[b, node] = np.where(mask, p, -1.0)[0]
        self.visits[b, node] = 0
        self.value_sum[b, node] = 0.0
        self.raw_value[b, node] = value

    def reroot(self, tree: int, action: int) -> bool:
        """Tree reuse: make the child reached by ``action`` the new root, keeping its sub-tree and its statistics.

        :return: ``False`` (and the tree is cleared) when that child was never expanded or is terminal;
            call :meth:`set_roots` then.
        """
        new = int(self.children[tree, 0, action]) if self.n_nodes[tree] else -1
        if new < 0 or self.terminal[tree, new]:
            self.clear(tree)
            return False
        keep, frontier = [], np.array([new])
        while frontier.size:
            keep.append(frontier)
            kids = self.children[tree, frontier].ravel()
            frontier = kids[kids >= 0]
        keep_idx = np.concatenate(keep)
        n, old_n = len(keep_idx), int(self.n_nodes[tree])
        remap = np.full(old_n, -1, np.int32)
        remap[keep_idx] = np.arange(n, dtype=np.int32)
        for arr in (self.visits, self.value_sum, self.raw_value, self.terminal, self.returns, self.prior):
            arr[tree, :n] = arr[tree, keep_idx]
        ch = self.children[tree, keep_idx]
        self.children[tree, :n] = np.where(ch >= 0, remap[np.maximum(ch, 0)], -1)
        self.children[tree, n:old_n] = -1
        self.visits[tree, n:old_n] = 0
        self.value_sum[tree, n:old_n] = 0.0
        self.terminal[tree, n:old_n] = False
        self.states[tree] = [self.states[tree][i] for i in keep_idx]
        self.n_nodes[tree] = n
        return True

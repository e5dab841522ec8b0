"""Monte Carlo tree search over ``B`` trees in lockstep, shaped like DeepMind's mctx: PUCT (R2 paper sec. 4,
Algorithm 1; appendix B) or Gumbel AlphaZero (Danihelka et al., ICLR 2022), chosen by :func:`make_search`.

One *simulation wave* descends every tree once (vectorised over the ``B`` trees with numpy), expands
one leaf per tree with the simulator, evaluates all new leaves with **one** call of the leaf evaluator
(one network forward pass for the whole batch, as in mctx) and backs the values up. With one tree
(solving a single instance) the descent runs on ``(1, K)`` row views with far less numpy overhead per
simulation; both paths call the same selection functions, so they build the same tree bit for bit.

Selection is a parameter (:class:`~sb3_r2.search.selection.Selection`): a root-prior transform, a root and
an interior selection function over :class:`~sb3_r2.search.selection.NodeStats` rows, and the summary of a
finished search (:class:`SearchOutput`). :func:`~sb3_r2.search.selection.puct` and
:func:`~sb3_r2.search.gumbel.gumbel` build the two we ship.
The arrays and their upkeep (growth, clearing, storing evaluations, tree reuse) are in
:mod:`sb3_r2.search.tree_storage`.

An unvisited action's ``Q`` is the parent's mean value (PUCT; Gumbel completes it with mctx's mixed value),
and a terminal child's ``Q`` is its terminal value against the *current* target (the terminal-value function,
recomputed on every visit, never cached). The search assumes deterministic transitions;
:meth:`BatchedMCTS.reroot` keeps the chosen child's sub-tree for the next move (tree reuse).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from sb3_r2.common.protocol import SearchableEnv
from sb3_r2.common.ranked_reward import ranked_values
from sb3_r2.search.gumbel import completed_q, gumbel
from sb3_r2.search.leaf_mixing import Rollout, check_mix, mixed_evaluator
from sb3_r2.search.selection import SEARCH_KINDS, SEARCH_SETTINGS, NodeStats, RootData, Selection, puct, visit_policy
from sb3_r2.search.simulators import (
    DeepCopySimulator,
    LeafEvaluator,
    TerminalValue,
    as_simulator,
    random_rollout_evaluator,
    stepped_playout,
)
from sb3_r2.search.tree_storage import TreeStorage

__all__ = [
    "SEARCH_KINDS",
    "BatchedMCTS",
    "DeepCopySimulator",
    "LeafEvaluator",
    "SearchOutput",
    "TerminalValue",
    "as_simulator",
    "make_search",
    "random_rollout_evaluator",
    "ranked_values",
    "stepped_playout",
    "visit_policy",
]

class SearchOutput(NamedTuple):
    """What :meth:`BatchedMCTS.search` returns, one row per searched tree (``K`` = ``n_actions``)."""

    visit_counts: np.ndarray  #: (n, K) int64 root children's visits (a reused tree's earlier visits included)
    q_values: np.ndarray  #: (n, K) float64 root children's Q, unvisited legal ones completed (mixed value), illegal -inf
    policy_target: np.ndarray  #: (n, K) float64 rows summing to 1, 0 on illegal actions
    root_value: np.ndarray  #: (n,) float64 mean value of the root
    selected_action: np.ndarray  #: (n,) int64 PUCT: most visited (lowest index on ties); Gumbel: sequential halving's


class BatchedMCTS(TreeStorage):
    """``B`` search trees searched in lockstep, sharing one simulator and one leaf evaluator.

    :param simulator: the env the search steps (:func:`as_simulator`); its states must be immutable snapshots.
    :param evaluate: leaf evaluator, called once per simulation wave on all new non-terminal leaves.
    :param terminal_value: value of a terminal state from its MDP return, called at every visit (R2: the
        ranked reward against the current threshold, :func:`sb3_r2.common.ranked_reward.ranked_values`).
    :param n_trees: ``B``, the number of trees (games searched together).
    :param n_actions: ``K``, size of the ``Discrete`` action space.
    :param c_puct: PUCT exploration constant (when ``selection`` is ``None``).
    :param dirichlet_alpha: concentration of the Dirichlet noise mixed into root priors (idem).
    :param dirichlet_fraction: weight of that noise, ``0`` disables it (idem).
    :param selection: the search algorithm; ``None``: PUCT with the three settings above (see :func:`make_search`).
    :param rng: randomness of the root noise (Dirichlet or Gumbel).
    :param initial_capacity: nodes per tree allocated up front (doubled when needed).
    :param track_incumbent: keep, per tree, the best terminal state any simulation reached (single-player MCTS's
        incumbent, Schadd et al. 2008): :meth:`take_incumbent`. One comparison per new terminal node.
    """

    def __init__(
        self,
        simulator: SearchableEnv,
        evaluate: LeafEvaluator,
        terminal_value: TerminalValue,
        *,
        n_trees: int,
        n_actions: int,
        c_puct: float = 1.25,
        dirichlet_alpha: float = 0.3,
        dirichlet_fraction: float = 0.25,
        selection: Selection | None = None,
        rng: np.random.Generator | None = None,
        initial_capacity: int = 256,
        track_incumbent: bool = False,
    ) -> None:
        if n_trees < 1 or n_actions < 1:
            raise ValueError(f"n_trees and n_actions must be >= 1, got {n_trees} and {n_actions}")
        self.sim = simulator
        self.evaluate = evaluate
        self.terminal_value = terminal_value
        self.n_trees, self.n_actions = int(n_trees), int(n_actions)
        self.selection = selection or puct(
            c_puct=c_puct, dirichlet_alpha=dirichlet_alpha, dirichlet_fraction=dirichlet_fraction
        )
        self.rng = rng if rng is not None else np.random.default_rng()
        b, c, k = self.n_trees, max(int(initial_capacity), 2), self.n_actions
        self.visits = np.zeros((b, c), np.int32)
        self.value_sum = np.zeros((b, c), np.float64)
        self.raw_value = np.zeros((b, c), np.float64)
        self.terminal = np.zeros((b, c), bool)
        self.returns = np.zeros((b, c), np.float64)
        self.prior = np.full((b, c, k), -1.0, np.float32)  # (B, C, K), -1 = illegal
        self.children = np.full((b, c, k), -1, np.int32)  # (B, C, K), -1 = not expanded
        # per search call, per root: the transformed prior, the Gumbel draws, the actions the root may select,
        # sequential halving's schedule and the root-child visits of this call
        self.root_prior = np.full((b, k), -1.0, np.float32)
        self.root_gumbel = np.zeros((b, k), np.float64)
        self.root_considered = np.zeros((b, k), bool)
        self.schedule = np.zeros((b, 0), np.int64)
        self.call_visits = np.zeros((b, k), np.int64)
        self.n_nodes = np.zeros(b, np.int64)
        self.states: list[list[Any]] = [[] for _ in range(b)]
        self.track_incumbent = bool(track_incumbent)
        self.incumbent_return = np.full(b, -np.inf)  # (B,) the best terminal return reached since take_incumbent
        self.incumbent_state: list[Any] = [None] * b
        self.one_tree_path = True  # search() on one tree runs the row-view descent (tests compare it with _wave)
        # profiling counters (seconds, counts)
        self.stats = {"simulations": 0, "waves": 0, "evaluate_s": 0.0, "env_s": 0.0, "search_s": 0.0}

    # ------------------------------------------------------------------ search
    def set_roots(self, trees: Sequence[int], states: Sequence[Any], returns: Sequence[float] | None = None) -> None:
        """Start fresh trees at non-terminal ``states`` and evaluate the roots in one batch.

        :param trees: tree indices, shape ``(n,)``.
        :param states: one simulator state per tree.
        :param returns: MDP return accumulated before each state (default 0).
        """
        trees = np.asarray(trees, dtype=np.int64)
        if len(trees) == 0:
            return
        rets = np.zeros(len(trees)) if returns is None else np.asarray(returns, dtype=np.float64)
        obs, masks = [], np.zeros((len(trees), self.n_actions), bool)
        for i, (b, st) in enumerate(zip(trees, states)):
            self.clear(int(b))
            self.sim.set_state(st)
            masks[i] = self.sim.action_masks()
            obs.append(self.sim.observe())
            self.states[b] = [st]
            self.n_nodes[b] = 1
        self.returns[trees, 0] = rets
        self.terminal[trees, 0] = False
        t0 = time.perf_counter()
        priors, values = self.evaluate(obs, [self.states[b][0] for b in trees], rets, masks)
        self.stats["evaluate_s"] += time.perf_counter() - t0
        self._store_eval(trees, np.zeros(len(trees), np.int64), masks, priors, values)

    def search(self, trees: Sequence[int], n_simulations: int, *, add_noise: bool = False) -> SearchOutput:
        """Run ``n_simulations`` simulation waves on ``trees`` (each must have a root).

        :param trees: tree indices, shape ``(n,)``.
        :param n_simulations: simulations per tree (added to what a reused tree already holds).
        :param add_noise: exploration: PUCT mixes Dirichlet noise into the root priors, Gumbel draws
            ``gumbel_scale * Gumbel(0, 1)``; without it the search is deterministic (given the evaluator).
        :return: the roots' :class:`SearchOutput`.
        """
        trees = np.asarray(trees, dtype=np.int64)
        if np.any(self.n_nodes[trees] == 0):
            raise RuntimeError("search() on a tree without a root; call set_roots() first")
        t0 = time.perf_counter()
        n_simulations = int(n_simulations)
        prior = self.prior[trees, 0]
        init = self.selection.root_init(prior, self.rng, add_noise=add_noise, n_simulations=n_simulations)
        self.root_prior[trees] = init.prior
        self.root_gumbel[trees] = 0.0 if init.gumbel is None else init.gumbel
        self.root_considered[trees] = prior >= 0 if init.considered is None else init.considered
        width = 0 if init.schedule is None else init.schedule.shape[1]
        if self.schedule.shape[1] != width:
            self.schedule = np.zeros((self.n_trees, width), np.int64)
        if width:
            self.schedule[trees] = init.schedule
        self.call_visits[trees] = 0
        if len(trees) == 1 and self.one_tree_path:
            b = int(trees[0])
            for _ in range(n_simulations):
                self._wave_one(b)
        else:
            for _ in range(n_simulations):
                self._wave(trees)
        out = self._output(trees)
        self.stats["search_s"] += time.perf_counter() - t0
        return out

    def _root_data(self, rows: np.ndarray | slice) -> RootData:
        return RootData(self.root_gumbel[rows], self.root_considered[rows], self.schedule[rows], self.call_visits[rows])

    def _select_root(self, s: NodeStats, trees: np.ndarray | slice) -> np.ndarray:
        """The selection's root rule on the roots of ``trees`` (its interior rule when it has none); the actions
        chosen count as this search call's visits (sequential halving's schedule)."""
        sel = self.selection
        a = sel.interior(s) if sel.root is None else sel.root(s, self._root_data(trees))
        self.call_visits[trees, a] += 1
        return a

    def _output(self, trees: np.ndarray) -> SearchOutput:
        s = self._gather(trees, np.zeros(len(trees), np.int64), self.root_prior[trees])
        policy, action = self.selection.summarize(s, self._root_data(trees))
        # no simulation yet (n_simulations = 0): the prior is the best policy there is
        empty = policy.sum(axis=1) <= 0
        if empty.any():
            policy[empty] = np.maximum(s.prior[empty], 0.0)
        q = completed_q(q=s.q, child_visits=s.child_visits, prior=s.prior, raw_value=s.raw_value)
        root_value = self.value_sum[trees, 0] / np.maximum(self.visits[trees, 0], 1)
        return SearchOutput(s.child_visits.astype(np.int64), q, policy, root_value, np.asarray(action, np.int64))

    def _stats(self, prior, cv, child_sum, child_term, returns, at, node_sum, nv, raw) -> NodeStats:
        """The one place where node statistics become :class:`NodeStats` rows (both descents call it).

        Unexpanded children (``-1``) read the last node slot of their tree, a sentinel that stays empty (0 visits,
        value 0, not terminal), so the gathers need no mask.
        ``returns[at]`` are the children's returns, read only when a child is terminal.
        """
        q = np.where(cv > 0, child_sum / np.maximum(cv, 1), (node_sum / np.maximum(nv, 1))[:, None])
        if child_term.any():
            q = np.where(child_term, self.terminal_value(returns[at]), q)
        return NodeStats(prior, q, cv, nv, raw)

    def _gather(self, tb: np.ndarray, nd: np.ndarray, prior: np.ndarray) -> NodeStats:
        """:class:`NodeStats` of nodes ``nd`` of trees ``tb`` (both ``(n,)``)."""
        ch = self.children[tb, nd]
        tbc = tb[:, None]
        return self._stats(
            prior,
            self.visits[tbc, ch],
            self.value_sum[tbc, ch],
            self.terminal[tbc, ch],
            self.returns,
            (tbc, ch),
            self.value_sum[tb, nd],
            self.visits[tb, nd],
            self.raw_value[tb, nd],
        )

    def _expand(self, b: int, parent: int, a: int) -> tuple[int, Any, float | None]:
        """Step the simulator from node ``parent`` of tree ``b`` by action ``a`` and store the new child.

        :return: ``(new node, its observation, its terminal value or None when it is not terminal)``; a
            non-terminal child still needs its evaluation (:meth:`_store_eval`).
        """
        self.sim.set_state(self.states[b][parent])
        ob, r, term, trunc, _ = self.sim.step(a)
        new_id = int(self.n_nodes[b])
        self.n_nodes[b] = new_id + 1
        self.states[b].append(self.sim.get_state())
        self.children[b, parent, a] = new_id
        self.returns[b, new_id] = self.returns[b, parent] + float(r)
        done = bool(term or trunc)
        self.terminal[b, new_id] = done
        if not done:
            return new_id, ob, None
        self.prior[b, new_id] = -1.0
        self.visits[b, new_id] = 0
        self.value_sum[b, new_id] = 0.0
        # every terminal state is expanded once, here: the incumbent sees each complete solution the tree reaches
        if self.track_incumbent and self.returns[b, new_id] > self.incumbent_return[b]:
            self.incumbent_return[b] = self.returns[b, new_id]
            self.incumbent_state[b] = self.states[b][new_id]
        return new_id, ob, float(self.terminal_value(self.returns[b, new_id : new_id + 1])[0])

    def take_incumbent(self, tree: int) -> tuple[float, Any] | None:
        """The best terminal ``(return, state)`` tree ``tree`` reached since the last call (re-roots and
        :meth:`set_roots` keep it: it belongs to the game, not to the tree), and forget it; ``None`` if none."""
        ret, state = float(self.incumbent_return[tree]), self.incumbent_state[tree]
        self.incumbent_return[tree], self.incumbent_state[tree] = -np.inf, None
        return None if state is None else (ret, state)

    def _wave_one(self, b: int) -> None:
        """:meth:`_wave` for one tree ``b``: the same selection functions on ``(1, K)`` row views instead of
        gathered ``(n, K)`` blocks, so it visits the same nodes and stores the same values bit for bit."""
        if int(self.n_nodes[b]) + 2 > self.capacity:  # + 1 new node, + 1 the sentinel
            self._grow(int(self.n_nodes[b]) + 2)
        visits, value_sum, terminal, returns = self.visits[b], self.value_sum[b], self.terminal[b], self.returns[b]
        children, raw, sel = self.children[b], self.raw_value[b], self.selection
        node, path = 0, [0]
        prior = self.root_prior[b : b + 1]
        while True:
            ch = children[node : node + 1]
            s = self._stats(
                prior, visits[ch], value_sum[ch], terminal[ch], returns, ch,
                value_sum[node : node + 1], visits[node : node + 1], raw[node : node + 1],
            )  # fmt: skip
            a = int(self._select_root(s, slice(b, b + 1))[0] if node == 0 else sel.interior(s)[0])
            nxt = int(ch[0, a])
            if nxt < 0:
                break
            node = nxt
            path.append(node)
            if terminal[node]:
                break
            prior = self.prior[b, node : node + 1]
        if nxt >= 0:  # a terminal re-visit: the leaf is the last node on the path
            value = float(self.terminal_value(returns[node : node + 1])[0])
        else:
            t0 = time.perf_counter()
            new_id, ob, done_value = self._expand(b, node, a)
            path.append(new_id)
            if done_value is not None:
                value = done_value
                self.stats["env_s"] += time.perf_counter() - t0
            else:
                mk = np.array(_mask(ob, self.sim), dtype=bool)[None]
                self.stats["env_s"] += time.perf_counter() - t0
                t0 = time.perf_counter()
                priors, v = self.evaluate([ob], [self.states[b][new_id]], returns[new_id : new_id + 1].copy(), mk)
                self.stats["evaluate_s"] += time.perf_counter() - t0
                value = float(np.asarray(v, dtype=np.float64)[0])
                self._store_one(b, new_id, mk, priors, value)
        for i in path:
            visits[i] += 1
            value_sum[i] += value
        self.stats["simulations"] += 1
        self.stats["waves"] += 1

    def _wave(self, trees: np.ndarray) -> None:
        """One simulation in every tree of ``trees``: select, expand, evaluate (one batch), back up."""
        n = len(trees)
        if int(self.n_nodes[trees].max()) + 2 > self.capacity:  # + 1 new node, + 1 the sentinel
            self._grow(int(self.n_nodes[trees].max()) + 2)
        ar = np.arange(n)
        node = np.zeros(n, np.int64)
        path = [node.copy()]  # per depth: node index per tree, -1 where the tree's path is shorter
        alive = np.ones(n, bool)
        exp_parent = np.full(n, -1, np.int64)
        exp_action = np.full(n, -1, np.int64)
        depth = 0
        while alive.any():
            idx = ar[alive]
            tb, nd = trees[idx], node[idx]
            if depth == 0:  # every tree is at its root
                a = self._select_root(self._gather(tb, nd, self.root_prior[tb]), tb)
            else:
                a = self.selection.interior(self._gather(tb, nd, self.prior[tb, nd]))
            nxt = self.children[tb, nd, a]
            level = np.full(n, -1, np.int64)
            new = nxt < 0
            exp_parent[idx[new]] = nd[new]
            exp_action[idx[new]] = a[new]
            level[idx[~new]] = nxt[~new]
            alive[idx[new]] = False
            stop_term = self.terminal[tb, nxt]  # the sentinel (nxt = -1) is not terminal
            alive[idx[stop_term]] = False
            node[idx[~new]] = nxt[~new]
            if (~new).any():
                path.append(level)
            depth += 1
        values = np.zeros(n)
        # terminal re-visits: the leaf is the last node on the path
        revisit = exp_parent < 0
        if revisit.any():
            tb = trees[revisit]
            values[revisit] = self.terminal_value(self.returns[tb, node[revisit]])
        # expansion: one env step per tree, then one evaluator call for all new non-terminal leaves
        leaf = np.full(n, -1, np.int64)
        t0 = time.perf_counter()
        pending, obs, masks = [], [], []
        for i in np.flatnonzero(~revisit):
            new_id, ob, done_value = self._expand(int(trees[i]), int(exp_parent[i]), int(exp_action[i]))
            leaf[i] = new_id
            if done_value is not None:
                values[i] = done_value
            else:
                pending.append(i)
                obs.append(ob)
                masks.append(_mask(ob, self.sim))
        self.stats["env_s"] += time.perf_counter() - t0
        if pending:
            pi = np.asarray(pending)
            tb, nodes = trees[pi], leaf[pi]
            mk = np.asarray(masks, dtype=bool)
            t0 = time.perf_counter()
            priors, v = self.evaluate(obs, [self.states[b][j] for b, j in zip(tb, nodes)], self.returns[tb, nodes], mk)
            self.stats["evaluate_s"] += time.perf_counter() - t0
            self._store_eval(tb, nodes, mk, priors, v)
            self.visits[tb, nodes] = 0  # counted again by the backup below
            self.value_sum[tb, nodes] = 0.0
            values[pi] = np.asarray(v, dtype=np.float64)
        # backup along the path (nodes are distinct within a tree, so plain fancy indexing is safe)
        has_leaf = leaf >= 0
        path.append(np.where(has_leaf, leaf, -1))
        for level in path:
            ok = level >= 0
            tb, nodes = trees[ok], level[ok]
            self.visits[tb, nodes] += 1
            self.value_sum[tb, nodes] += values[ok]
        self.stats["simulations"] += n
        self.stats["waves"] += 1


def _mask(ob: Any, sim: SearchableEnv) -> Any:
    """The legal actions after a step: the step's observation already carries them as ``action_mask`` (the
    candidate-set envs); other simulators are asked (``action_masks``)."""
    if type(ob) is dict and "action_mask" in ob:
        return ob["action_mask"]
    return sim.action_masks()


def make_search(
    simulator: SearchableEnv,
    evaluate: LeafEvaluator,
    terminal_value: TerminalValue,
    *,
    kind: str = "puct",
    n_trees: int,
    n_actions: int,
    c_puct: float = 1.25,
    dirichlet_alpha: float = 0.3,
    dirichlet_fraction: float = 0.25,
    max_considered_actions: int = 16,
    gumbel_scale: float = 1.0,
    c_visit: float = 50.0,
    c_scale: float = 1.0,
    rng: np.random.Generator | None = None,
    track_incumbent: bool = False,
    rollout: Rollout | None = None,
    rollout_mix: float = 0.0,
) -> BatchedMCTS:
    """A :class:`BatchedMCTS` running PUCT (AlphaZero) or Gumbel AlphaZero (Danihelka et al., ICLR 2022), complete:
    its selection, its leaf evaluator (with roll-outs mixed in) and whether it keeps an incumbent.

    :param simulator: the env the search steps (:func:`as_simulator`).
    :param evaluate: leaf evaluator (one call per wave).
    :param terminal_value: value of terminal states from their MDP return, read at every visit.
    :param kind: ``"puct"`` or ``"gumbel"``.
    :param n_trees: ``B``; :param n_actions: ``K``.
    :param c_puct: PUCT exploration constant (PUCT only).
    :param dirichlet_alpha: Dirichlet root-noise concentration (PUCT only).
    :param dirichlet_fraction: Dirichlet root-noise weight, ``0`` disables it (PUCT only).
    :param max_considered_actions: ``m``, actions sequential halving considers at the root (Gumbel only).
    :param gumbel_scale: scale of the root Gumbel draws with ``add_noise`` (Gumbel only).
    :param c_visit: ``sigma``'s visit offset (Gumbel only, mctx's ``maxvisit_init``).
    :param c_scale: ``sigma``'s scale (Gumbel only, mctx's ``value_scale``).
    :param rng: randomness of the root noise.
    :param track_incumbent: keep each tree's best terminal state (:meth:`BatchedMCTS.take_incumbent`).
    :param rollout: the roll-out policy whose values are mixed into ``evaluate``'s
        (:func:`~sb3_r2.search.leaf_mixing.mixed_evaluator`), built by the caller that knows the problem.
    :param rollout_mix: ``lambda`` of that mix; ``0``: ``evaluate`` alone (no roll-outs at all).
    :raises ValueError: for an unknown ``kind``, ``max_considered_actions < 1``, a ``rollout_mix`` outside
        ``[0, 1]``, or one above 0 without a ``rollout``.
    """
    if kind not in _SELECTIONS:
        raise ValueError(f"search kind must be one of {', '.join(SEARCH_KINDS)}, got {kind!r}")
    given = {
        "c_puct": c_puct,
        "dirichlet_alpha": dirichlet_alpha,
        "dirichlet_fraction": dirichlet_fraction,
        "max_considered_actions": max_considered_actions,
        "gumbel_scale": gumbel_scale,
        "c_visit": c_visit,
        "c_scale": c_scale,
    }
    selection = _SELECTIONS[kind](**{name: given[name] for name in SEARCH_SETTINGS[kind]})
    if check_mix(rollout_mix) and rollout is None:
        raise ValueError("rollout_mix > 0 needs a roll-out policy (rollout=)")
    return BatchedMCTS(
        simulator,
        mixed_evaluator(evaluate, rollout, terminal_value, rollout_mix),
        terminal_value,
        n_trees=n_trees,
        n_actions=n_actions,
        selection=selection,
        rng=rng,
        track_incumbent=track_incumbent,
    )


#: the selection each search kind builds, from its :data:`~sb3_r2.search.selection.SEARCH_SETTINGS`
_SELECTIONS = {"puct": puct, "gumbel": gumbel}

"""PUCT Monte Carlo tree search over ``B`` trees in lockstep (R2 paper sec. 4, Algorithm 1; appendix B).

One *simulation wave* descends every tree once (vectorised over the ``B`` trees with numpy), expands
one leaf per tree with the simulator, evaluates all new leaves with **one** call of the leaf evaluator
(one network forward pass for the whole batch, as in DeepMind's mctx) and backs the values up. With one
tree (solving a single instance) the same wave runs on ``(K,)`` rows in plain Python, which builds the
same tree bit for bit with far less numpy overhead per simulation.

Storage is array based, like mctx: node ``i`` of tree ``b`` has ``visits[b, i]``, ``value_sum[b, i]``,
``terminal[b, i]``, ``returns[b, i]`` (the MDP return accumulated from the start of the game) and, per
action ``a`` of ``K``, ``prior[b, i, a]`` (``-1`` where ``a`` is illegal) and ``children[b, i, a]``
(``-1`` until expanded). An expanded node counts its own evaluation as one visit, so
``visits = 1 + sum(children visits)``. Env states (opaque, immutable snapshots of the search protocol,
:mod:`sb3_r2.common.protocol`) are kept in one Python list per tree.

Selection uses PUCT, ``argmax_a Q(s, a) + c_puct P(s, a) sqrt(N(s)) / (1 + N(s, a))``; an unvisited
action's ``Q`` is the parent's mean value, and a terminal child's ``Q`` is its terminal value against the
*current* target (recomputed on every visit, never cached). The search assumes deterministic transitions;
:meth:`BatchedMCTS.reroot` keeps the chosen child's sub-tree for the next move (tree reuse).

Leaf evaluators (:data:`LeafEvaluator`) return priors and values for a batch of new non-terminal leaves:
the network (R2Zero) or uniform priors with one random roll-out per leaf (the paper's plain MCTS,
:func:`random_rollout_evaluator`).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from sb3_r2.common.protocol import is_searchable

__all__ = [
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

#: ``(obs, states, returns (n,), masks (n, K) bool) -> (priors (n, K), values (n,))`` for ``n`` new leaves.
LeafEvaluator = Callable[[list[Any], list[Any], np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
#: ``returns (...,) -> values (...,)``: the value of terminal states with these MDP returns.
TerminalValue = Callable[[np.ndarray], np.ndarray]


# TEMPORARY SHIM (driver branch): the search/driver contract of round 7, so that the game driver is written against it.
# The search helper's mcts.py replaces everything from here to "END SHIM", and the return of BatchedMCTS.search().
class SearchOutput(NamedTuple):
    """What :meth:`BatchedMCTS.search` returns, one row per tree searched (``K`` = ``n_actions``)."""

    visit_counts: np.ndarray  # (n, K) int64
    q_values: np.ndarray  # (n, K) float64, -inf where unvisited (the shim does not complete them)
    policy_target: np.ndarray  # (n, K) float64, rows sum to 1
    root_value: np.ndarray  # (n,) float64
    selected_action: np.ndarray  # (n,) int64


def make_search(
    simulator: Any,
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
    rng: np.random.Generator | None = None,
) -> BatchedMCTS:
    """The search of ``kind`` (shim: only ``"puct"``)."""
    if kind == "gumbel":
        raise NotImplementedError("Gumbel search is not in this branch yet")
    if kind != "puct":
        raise ValueError(f"unknown search kind {kind!r}")
    return BatchedMCTS(
        simulator,
        evaluate,
        terminal_value,
        n_trees=n_trees,
        n_actions=n_actions,
        c_puct=c_puct,
        dirichlet_alpha=dirichlet_alpha,
        dirichlet_fraction=dirichlet_fraction,
        rng=rng,
    )


# END SHIM


def ranked_values(returns: np.ndarray, *, threshold: float, max_reward: float | None = None, tie: float = 0.0) -> np.ndarray:
    """Eq. 2 of the paper over an array, for use inside search.

    :param returns: raw MDP returns, any shape.
    :param threshold: ``r_alpha``; NaN means Rank-Free and returns ``returns`` unchanged (as float64).
    :param max_reward: returns ``>=`` this are ``+1`` (eq. 2's ``r = 1``); ``None``: no such rule.
    :param tie: value of a return equal to the threshold. Training targets draw a fair coin there;
        inside search we use its expectation, ``0``, so that the search is deterministic and consumes no
        randomness.
    :return: float64 array of the same shape, in ``{-1, tie, +1}``.
    """
    r = np.asarray(returns, dtype=np.float64)
    if np.isnan(threshold):
        return r.copy()
    z = np.where(r > threshold, 1.0, np.where(r < threshold, -1.0, tie))
    if max_reward is not None:
        z = np.where(r >= max_reward, 1.0, z)
    return z


def visit_policy(counts: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """MCTS-improved policy ``pi(a|s) ∝ N(s, a)^(1/temperature)`` (Algorithm 1).

    :param counts: root visit counts, shape ``(B, K)``.
    :param temperature: ``0`` gives a one-hot on the most visited action (lowest index on ties).
    :return: ``(B, K)`` float64 rows summing to 1.
    """
    counts = np.asarray(counts, dtype=np.float64)
    if temperature == 0:
        out = np.zeros_like(counts)
        out[np.arange(len(counts)), counts.argmax(axis=1)] = 1.0
        return out
    top = counts.max(axis=1, keepdims=True)
    w = (counts / np.where(top > 0, top, 1.0)) ** (1.0 / temperature) if temperature != 1 else counts.copy()
    total = w.sum(axis=1, keepdims=True)
    return w / np.where(total > 0, total, 1.0)


class DeepCopySimulator:
    """Search-protocol adapter for a small gymnasium env without ``get_state``/``set_state``.

    States are deep copies of ``(env, last observation)``; fine for small envs, slow for big ones.

    :param env: a gymnasium env with a ``Discrete`` action space (``action_masks()`` is used if present).
    """

    def __init__(self, env: Any) -> None:
        if not isinstance(env.action_space, spaces.Discrete):
            raise TypeError(f"tree search needs a Discrete action space, got {env.action_space}")
        self.env = env
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self._obs: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def get_state(self) -> Any:
        return copy.deepcopy((self.env, self._obs))

    def set_state(self, state: Any) -> None:
        self.env, self._obs = copy.deepcopy(state)

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._obs = obs
        return obs, float(reward), bool(terminated), bool(truncated), info

    def observe(self) -> Any:
        return self._obs

    def action_masks(self) -> np.ndarray:
        fn = getattr(self.env, "action_masks", None) or getattr(getattr(self.env, "unwrapped", None), "action_masks", None)
        if fn is None:
            return np.ones(self.action_space.n, dtype=bool)
        return np.asarray(fn(), dtype=bool)


def as_simulator(env: Any) -> Any:
    """The object tree search steps: the unwrapped env if it is searchable, else a :class:`DeepCopySimulator`.

    :param env: a gymnasium env (wrapped or not).
    :raises TypeError: if the action space is not ``Discrete``.
    """
    if isinstance(env, DeepCopySimulator):
        return env
    base = getattr(env, "unwrapped", env)
    if not isinstance(base.action_space, spaces.Discrete):
        raise TypeError(f"tree search needs a Discrete action space, got {base.action_space}")
    if is_searchable(base):
        return base
    return DeepCopySimulator(env)


def stepped_playout(simulator: Any, state: Any, rng: np.random.Generator, ret: float = 0.0) -> float:
    """Uniformly random legal moves from ``state`` to the end, through ``simulator.step``.

    :param simulator: the search simulator (see :func:`as_simulator`); left at the final state.
    :param state: where the roll-out starts.
    :param rng: one ``rng.integers(n_legal)`` draw per move.
    :param ret: the return so far; the rewards of the roll-out are added to it in order.
    :return: ``ret`` plus the roll-out's rewards.
    """
    simulator.set_state(state)
    done = False
    while not done:
        legal = np.flatnonzero(simulator.action_masks())
        _, r, term, trunc, _ = simulator.step(int(legal[rng.integers(len(legal))]))
        ret += float(r)
        done = term or trunc
    return ret


def random_rollout_evaluator(simulator: Any, terminal_value: TerminalValue, rng: np.random.Generator) -> LeafEvaluator:
    """Plain MCTS leaf evaluation (appendix B): uniform priors, one uniformly random roll-out per leaf.

    :param simulator: the search simulator (see :func:`as_simulator`). One with a
        ``random_playout(state, rng) -> float`` method (the reward still to come after uniformly random
        moves, drawn as ``rng.integers(n_legal)``, like ``BinPackEnv``'s) plays the roll-outs itself;
        otherwise they are stepped (:func:`stepped_playout`).
    :param terminal_value: maps the roll-out's final MDP return to a value.
    :param rng: roll-out randomness.
    """
    playout = getattr(simulator, "random_playout", None)

    def evaluate(obs: list[Any], states: list[Any], returns: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        final = np.empty(len(states))
        for i, state in enumerate(states):
            if playout is not None:
                final[i] = float(returns[i]) + playout(state, rng)
            else:
                final[i] = stepped_playout(simulator, state, rng, float(returns[i]))
        priors = masks / np.maximum(masks.sum(axis=1, keepdims=True), 1)
        return priors, terminal_value(final)

    return evaluate


class BatchedMCTS:
    """``B`` PUCT search trees searched in lockstep, sharing one simulator and one leaf evaluator.

    :param simulator: object with ``get_state``/``set_state``/``step``/``action_masks``/``observe``
        (:func:`as_simulator`); states must be immutable snapshots.
    :param evaluate: leaf evaluator, called once per simulation wave on all new non-terminal leaves.
    :param terminal_value: value of a terminal state from its MDP return, called at every visit (R2: the
        ranked reward against the current threshold, :func:`ranked_values`).
    :param n_trees: ``B``, the number of trees (games searched together).
    :param n_actions: ``K``, size of the ``Discrete`` action space.
    :param c_puct: PUCT exploration constant.
    :param dirichlet_alpha: concentration of the Dirichlet noise mixed into root priors.
    :param dirichlet_fraction: weight of that noise (``0`` disables it).
    :param rng: randomness of the root noise.
    :param initial_capacity: nodes per tree allocated up front (doubled when needed).
    """

    def __init__(
        self,
        simulator: Any,
        evaluate: LeafEvaluator,
        terminal_value: TerminalValue,
        *,
        n_trees: int,
        n_actions: int,
        c_puct: float = 1.25,
        dirichlet_alpha: float = 0.3,
        dirichlet_fraction: float = 0.25,
        rng: np.random.Generator | None = None,
        initial_capacity: int = 256,
    ) -> None:
        if n_trees < 1 or n_actions < 1:
            raise ValueError(f"n_trees and n_actions must be >= 1, got {n_trees} and {n_actions}")
        self.sim = simulator
        self.evaluate = evaluate
        self.terminal_value = terminal_value
        self.n_trees, self.n_actions = int(n_trees), int(n_actions)
        self.c_puct = float(c_puct)
        self.dirichlet_alpha = float(dirichlet_alpha)
        self.dirichlet_fraction = float(dirichlet_fraction)
        self.rng = rng if rng is not None else np.random.default_rng()
        b, c, k = self.n_trees, max(int(initial_capacity), 2), self.n_actions
        self.visits = np.zeros((b, c), np.int32)
        self.value_sum = np.zeros((b, c), np.float64)
        self.terminal = np.zeros((b, c), bool)
        self.returns = np.zeros((b, c), np.float64)
        self.prior = np.full((b, c, k), -1.0, np.float32)  # (B, C, K), -1 = illegal
        self.children = np.full((b, c, k), -1, np.int32)  # (B, C, K), -1 = not expanded
        self.root_prior = np.full((b, k), -1.0, np.float32)  # (B, K) root priors with noise
        self.n_nodes = np.zeros(b, np.int64)
        self.states: list[list[Any]] = [[] for _ in range(b)]
        # profiling counters (seconds, counts)
        self.stats = {"simulations": 0, "waves": 0, "evaluate_s": 0.0, "env_s": 0.0, "search_s": 0.0}

    # ------------------------------------------------------------------ storage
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

    def _store_eval(self, trees: np.ndarray, nodes: np.ndarray, masks: np.ndarray, priors: np.ndarray, values) -> None:
        p = np.where(masks, np.asarray(priors, dtype=np.float64), 0.0)
        total = p.sum(axis=1, keepdims=True)
        uniform = masks / np.maximum(masks.sum(axis=1, keepdims=True), 1)
        p = np.where(total > 0, p / np.where(total > 0, total, 1.0), uniform)
        self.prior[trees, nodes] = np.where(masks, p, -1.0)
        self.visits[trees, nodes] = 1
        self.value_sum[trees, nodes] = np.asarray(values, dtype=np.float64)

    def reroot(self, tree: int, action: int) -> bool:
        """Tree reuse: make the child reached by ``action`` the new root, keeping its sub-tree.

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
        for arr in (self.visits, self.value_sum, self.terminal, self.returns, self.prior):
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

    def root_state(self, tree: int) -> Any:
        return self.states[tree][0]

    # ------------------------------------------------------------------ search
    def search(self, trees: Sequence[int], n_simulations: int, *, add_noise: bool = False) -> SearchOutput:
        """Run ``n_simulations`` simulation waves on ``trees`` (each must have a root).

        :param trees: tree indices, shape ``(n,)``.
        :param n_simulations: simulations per tree (added to what a reused tree already holds).
        :param add_noise: mix Dirichlet noise into the root priors (self-play exploration).
        :return: the roots' :class:`SearchOutput`.
        """
        trees = np.asarray(trees, dtype=np.int64)
        if np.any(self.n_nodes[trees] == 0):
            raise RuntimeError("search() on a tree without a root; call set_roots() first")
        t0 = time.perf_counter()
        p = self.prior[trees, 0].astype(np.float64)
        if add_noise and self.dirichlet_fraction > 0:
            f = self.dirichlet_fraction
            for i in range(len(trees)):
                legal = p[i] >= 0
                m = int(legal.sum())
                if m > 1:
                    p[i, legal] = (1 - f) * p[i, legal] + f * self.rng.dirichlet(np.full(m, self.dirichlet_alpha))
        self.root_prior[trees] = p
        if len(trees) == 1:  # a single tree (solving one instance): the scalar descent has far less numpy overhead
            b = int(trees[0])
            for _ in range(int(n_simulations)):
                self._wave_one(b)
        else:
            for _ in range(int(n_simulations)):
                self._wave(trees)
        self.stats["search_s"] += time.perf_counter() - t0
        counts = self.root_counts(trees)  # SHIM from here to the return
        ch = self.children[trees, 0]
        cv = np.where(ch >= 0, self.visits[trees[:, None], np.maximum(ch, 0)], 0)
        cs = np.where(ch >= 0, self.value_sum[trees[:, None], np.maximum(ch, 0)], 0.0)
        q = np.where(cv > 0, cs / np.maximum(cv, 1), -np.inf)
        return SearchOutput(counts, q, visit_policy(counts), self.root_values(trees), counts.argmax(axis=1))

    def root_counts(self, trees: Sequence[int]) -> np.ndarray:
        """Visit counts of the root's children, shape ``(n, K)``."""
        trees = np.asarray(trees, dtype=np.int64)
        ch = self.children[trees, 0]
        return np.where(ch >= 0, self.visits[trees[:, None], np.maximum(ch, 0)], 0).astype(np.int64)

    def root_values(self, trees: Sequence[int]) -> np.ndarray:
        """Mean value of each root, shape ``(n,)``."""
        trees = np.asarray(trees, dtype=np.int64)
        return self.value_sum[trees, 0] / np.maximum(self.visits[trees, 0], 1)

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
        return new_id, ob, float(self.terminal_value(self.returns[b, new_id : new_id + 1])[0])

    def _wave_one(self, b: int) -> None:
        """:meth:`_wave` for one tree ``b``: the same selection arithmetic on ``(K,)`` rows instead of ``(n, K)``
        blocks, so it visits the same nodes and stores the same values bit for bit (tested against it)."""
        if int(self.n_nodes[b]) + 1 > self.capacity:
            self._grow(int(self.n_nodes[b]) + 1)
        visits, value_sum, terminal, returns, children = (
            self.visits[b],
            self.value_sum[b],
            self.terminal[b],
            self.returns[b],
            self.children[b],
        )
        neg = np.finfo(np.float64).min
        node, path = 0, [0]
        prior = self.root_prior[b]
        while True:
            ch = children[node]
            chc = np.maximum(ch, 0)
            cv = np.where(ch >= 0, visits[chc], 0)
            nv = visits[node]
            q = np.where(cv > 0, value_sum[chc] / np.maximum(cv, 1), value_sum[node] / max(nv, 1))
            term = (ch >= 0) & terminal[chc]
            if term.any():
                q = np.where(term, self.terminal_value(returns[chc]), q)
            score = q + self.c_puct * prior * (np.sqrt(nv) / (1.0 + cv))
            a = int(np.where(prior >= 0, score, neg).argmax())
            nxt = int(ch[a])
            if nxt < 0:
                break
            node = nxt
            path.append(node)
            if terminal[node]:
                break
            prior = self.prior[b, node]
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
                mk = np.array(self.sim.action_masks(), dtype=bool)[None]
                self.stats["env_s"] += time.perf_counter() - t0
                t0 = time.perf_counter()
                priors, v = self.evaluate([ob], [self.states[b][new_id]], returns[new_id : new_id + 1].copy(), mk)
                self.stats["evaluate_s"] += time.perf_counter() - t0
                tb, nodes = np.array([b]), np.array([new_id])
                self._store_eval(tb, nodes, mk, priors, v)
                visits[new_id] = 0  # counted again by the backup below
                value_sum[new_id] = 0.0
                value = float(np.asarray(v, dtype=np.float64)[0])
        for i in path:
            visits[i] += 1
            value_sum[i] += value
        self.stats["simulations"] += 1
        self.stats["waves"] += 1

    def _wave(self, trees: np.ndarray) -> None:
        """One simulation in every tree of ``trees``: select, expand, evaluate (one batch), back up."""
        n = len(trees)
        if int(self.n_nodes[trees].max()) + 1 > self.capacity:
            self._grow(int(self.n_nodes[trees].max()) + 1)
        ar = np.arange(n)
        node = np.zeros(n, np.int64)
        path = [node.copy()]  # per depth: node index per tree, -1 where the tree's path is shorter
        alive = np.ones(n, bool)
        exp_parent = np.full(n, -1, np.int64)
        exp_action = np.full(n, -1, np.int64)
        depth = 0
        neg = np.finfo(np.float64).min
        while alive.any():
            idx = ar[alive]
            tb, nd = trees[idx], node[idx]
            prior = self.root_prior[tb] if depth == 0 else self.prior[tb, nd]  # (n_a, K)
            ch = self.children[tb, nd]  # (n_a, K)
            has = ch >= 0
            chc = np.maximum(ch, 0)
            cv = np.where(has, self.visits[tb[:, None], chc], 0)
            nv = self.visits[tb, nd]
            parent_q = self.value_sum[tb, nd] / np.maximum(nv, 1)
            q = np.where(cv > 0, self.value_sum[tb[:, None], chc] / np.maximum(cv, 1), parent_q[:, None])
            term = has & self.terminal[tb[:, None], chc]
            if term.any():
                q = np.where(term, self.terminal_value(self.returns[tb[:, None], chc]), q)
            score = q + self.c_puct * prior * (np.sqrt(nv)[:, None] / (1.0 + cv))
            score = np.where(prior >= 0, score, neg)
            a = score.argmax(axis=1)
            nxt = ch[np.arange(len(idx)), a]
            level = np.full(n, -1, np.int64)
            new = nxt < 0
            exp_parent[idx[new]] = nd[new]
            exp_action[idx[new]] = a[new]
            level[idx[~new]] = nxt[~new]
            alive[idx[new]] = False
            stop_term = ~new & self.terminal[tb, np.maximum(nxt, 0)]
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
                masks.append(self.sim.action_masks())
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

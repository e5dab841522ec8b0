"""Simulators and leaf evaluators for tree search (:mod:`sb3_r2.search.mcts`).

:func:`as_simulator` gives the object the search steps: a :class:`~sb3_r2.common.protocol.SearchableEnv` as it is,
any other small gymnasium env through :class:`DeepCopySimulator`. :func:`random_rollout_evaluator` is the plain
MCTS leaf evaluation of the R2 paper's appendix B (uniform priors, one random roll-out per leaf), and
:func:`network_evaluator` the evaluation by a set network (the R2 paper's sec. 4.2), in self-play and at inference.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_r2.common.protocol import SearchableEnv, is_searchable
from sb3_r2.search.search_wrappers import TimeLimitSimulator, search_wrappers, warn_bypassed

__all__ = [
    "DeepCopySimulator",
    "LeafEvaluator",
    "TerminalValue",
    "as_simulator",
    "network_evaluator",
    "random_rollout_evaluator",
    "stepped_playout",
]

#: ``(obs, states, returns (n,), masks (n, K) bool) -> (priors (n, K), values (n,))`` for ``n`` new leaves.
LeafEvaluator = Callable[[list[Any], list[Any], np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
#: ``returns (...,) -> values (...,)``: the value of terminal states with these MDP returns.
TerminalValue = Callable[[np.ndarray], np.ndarray]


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
        if fn is not None:
            return np.asarray(fn(), dtype=bool)
        # the search reads a new leaf's mask from its observation (mcts._mask): the root must agree
        if type(self._obs) is dict and "action_mask" in self._obs:
            return np.asarray(self._obs["action_mask"], dtype=bool)
        return np.ones(self.action_space.n, dtype=bool)


def as_simulator(env: Any) -> SearchableEnv:
    """The object tree search steps: the unwrapped env if it is searchable, else a :class:`DeepCopySimulator`.

    A searchable env's wrappers are not stepped (:mod:`sb3_r2.search.search_wrappers`): a ``TimeLimit`` is
    honoured through a :class:`~sb3_r2.search.search_wrappers.TimeLimitSimulator` (the step count in the state),
    ``Monitor``, ``OrderEnforcing``, ``PassiveEnvChecker`` and ``RecordEpisodeStatistics`` change nothing the
    search sees, and any other wrapper gets one
    :class:`~sb3_r2.search.search_wrappers.BypassedWrapperWarning` per env. A deep-copied env keeps its wrappers.

    :param env: a gymnasium env (wrapped or not).
    :raises TypeError: if the action space is not ``Discrete``.
    """
    if isinstance(env, (DeepCopySimulator, TimeLimitSimulator)):
        return env
    base = getattr(env, "unwrapped", env)
    if not isinstance(base.action_space, spaces.Discrete):
        raise TypeError(f"tree search needs a Discrete action space, got {base.action_space}")
    if not is_searchable(base):
        return DeepCopySimulator(env)
    limit, elapsed, bypassed = search_wrappers(env)
    warn_bypassed(env, bypassed)
    return base if limit is None else TimeLimitSimulator(base, limit, elapsed)


def stepped_playout(simulator: SearchableEnv, state: Any, rng: np.random.Generator, ret: float = 0.0) -> float:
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


def random_rollout_evaluator(
    simulator: SearchableEnv, terminal_value: TerminalValue, rng: np.random.Generator
) -> LeafEvaluator:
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


def network_evaluator(policy: Any) -> LeafEvaluator:
    """Leaf evaluation by a set-network policy: its priors and values of the leaves' candidate sets in one batch.

    :param policy: offers ``evaluate_numpy(actions, masks[, items])`` and ``item_key`` (the observation key of the
        unplaced items it also reads, or ``None``), as :class:`~sb3_r2.r2zero.policies.SetPolicy` does.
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

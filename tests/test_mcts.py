"""Batched PUCT search (sb3_r2/search/mcts.py): optimality on tiny instances, tree invariants, reuse, batching."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.search.game_driver import play_games
from sb3_r2.search.mcts import (
    BatchedMCTS,
    DeepCopySimulator,
    as_simulator,
    random_rollout_evaluator,
    ranked_values,
    visit_policy,
)

th.set_num_threads(1)


def identity(r):
    return np.asarray(r, dtype=np.float64)


def best_return(env: BinPackEnv, state) -> float:
    """Exhaustive optimum from ``state`` (tiny instances only)."""
    env.set_state(state)
    legal = np.flatnonzero(env.action_masks())
    best = 0.0
    for a in legal:
        env.set_state(state)
        _, r, done, _, _ = env.step(int(a))
        best = max(best, r if done else best_return(env, env.get_state()))
    return best


def plain_search(env, n_trees: int, seed: int = 0, c_puct: float = 0.5) -> BatchedMCTS:
    rng = np.random.default_rng(seed)
    rollout = BinPackEnv(dim=env.dim, n_items=env.n_items) if isinstance(env, BinPackEnv) else env
    return BatchedMCTS(
        env,
        random_rollout_evaluator(rollout, identity, rng),
        identity,
        n_trees=n_trees,
        n_actions=env.action_space.n,
        c_puct=c_puct,
        dirichlet_fraction=0.0,
        rng=rng,
    )


def check_invariants(s: BatchedMCTS, tree: int) -> None:
    n = int(s.n_nodes[tree])
    assert len(s.states[tree]) == n
    for i in range(n):
        ch = s.children[tree, i]
        kids = ch[ch >= 0]
        assert np.all(kids < n) and np.all(kids > 0)
        assert np.all(s.prior[tree, i][ch >= 0] >= 0), "a child behind an illegal action"
        if not s.terminal[tree, i]:
            assert s.visits[tree, i] == 1 + s.visits[tree, kids].sum()
    assert np.all(s.children[tree, n:] == -1)


@pytest.mark.parametrize("dim,seed", [(2, 1), (2, 7), (3, 3)])
def test_plain_mcts_finds_optimum_of_tiny_instance(dim, seed):
    items = generate(dim, 3, 4, np.random.default_rng(seed))
    env = BinPackEnv(dim=dim, n_items=3)
    env.reset(options={"items": items})
    root = env.get_state()
    optimum = best_return(env, root)
    game = play_games(plain_search(env, 1, seed), env, [root], n_simulations=300).games[0]
    assert game.episode_return == pytest.approx(optimum)


class FirstActionObservation(BinPackEnv):
    """An env whose step observation allows only action 0 (``action_masks`` still lists every candidate)."""

    def step(self, action):
        ob, r, term, trunc, info = super().step(action)
        return {**ob, "action_mask": np.arange(len(ob["action_mask"])) == 0}, r, term, trunc, info


@pytest.mark.parametrize("one_tree_path", [True, False])
def test_expansion_takes_the_mask_from_the_step_observation(one_tree_path):
    """A new leaf's legal actions are the step observation's ``action_mask`` (no second ``action_masks`` call)."""
    env = FirstActionObservation(dim=2, n_items=5)
    env.reset(seed=2)
    search = plain_search(env, 1, seed=2)
    search.one_tree_path = one_tree_path
    search.set_roots([0], [env.get_state()])
    search.search([0], 30)
    n = int(search.n_nodes[0])
    live = ~search.terminal[0, 1:n]
    assert live.sum() > 1 and (search.prior[0, 0] >= 0).sum() > 1  # the root: action_masks, every candidate
    assert np.all(search.prior[0, 1:n][live, 0] >= 0) and np.all(search.prior[0, 1:n][live, 1:] == -1)


def test_tree_invariants_and_reuse():
    env = BinPackEnv(dim=2, n_items=6)
    states = []
    for k in range(3):
        env.reset(seed=k)
        states.append(env.get_state())
    s = plain_search(env, 3)
    s.set_roots([0, 1, 2], states)
    out = s.search([0, 1, 2], 40)
    counts = out.visit_counts
    assert counts.shape == (3, env.action_space.n)
    assert np.all(counts.sum(axis=1) == 40)  # root visit = 1 (its own evaluation) + 40 simulations
    for b in range(3):
        check_invariants(s, b)
    a = int(counts[0].argmax())
    child = s.children[0, 0, a]
    child_visits = s.visits[0, child]
    assert s.reroot(0, a)
    assert s.visits[0, 0] == child_visits
    check_invariants(s, 0)
    s.search([0], 10)
    check_invariants(s, 0)
    assert s.visits[0, 0] == child_visits + 10


def test_one_evaluator_call_per_wave():
    env = BinPackEnv(dim=2, n_items=8)
    calls = []

    def evaluate(obs, states, returns, masks):
        calls.append(len(obs))
        return masks / masks.sum(axis=1, keepdims=True), np.zeros(len(obs))

    s = BatchedMCTS(env, evaluate, identity, n_trees=5, n_actions=env.action_space.n, dirichlet_fraction=0.0)
    states = []
    for k in range(5):
        env.reset(seed=k)
        states.append(env.get_state())
    s.set_roots(range(5), states)
    assert calls == [5]
    s.search(range(5), 6)
    assert calls[1:] == [5] * 6  # early waves: no terminal leaves, so every tree adds one leaf to the one batch


def _ranked(r):
    return ranked_values(r, threshold=0.8, max_reward=1.0)


@pytest.mark.parametrize("evaluator", ["rollout", "network"])
@pytest.mark.parametrize("dim,n_items,side,sims", [(2, 3, 4, 150), (3, 3, 4, 150), (2, 12, 10, 60), (3, 9, 10, 60)])
def test_single_tree_descent_matches_the_batched_wave(dim, n_items, side, sims, evaluator):
    """search() on one tree takes the scalar path (_wave_one); it must build the tree _wave builds, bit for bit:
    the same nodes, visits, values and priors, and the same draws of a roll-out evaluator's generator (small
    instances with many simulations re-visit terminal nodes, scored by a ranked terminal value)."""
    from sb3_r2.r2zero.r2zero import R2Zero

    env = BinPackEnv(dim=dim, n_items=n_items)
    env.reset(options={"items": generate(dim, n_items, side, np.random.default_rng(n_items))})
    root = env.get_state()
    model = R2Zero("SetPolicy", BinPackEnv(dim=dim, n_items=n_items), seed=0, device="cpu") if evaluator == "network" else None
    trees = []
    for _ in range(2):
        rng = np.random.default_rng(5)
        rollout = BinPackEnv(dim=dim, n_items=n_items)
        evaluate = model._network_evaluator() if model else random_rollout_evaluator(rollout, _ranked, rng)
        s = BatchedMCTS(env, evaluate, _ranked, n_trees=1, n_actions=env.action_space.n, dirichlet_fraction=0.0, rng=rng)
        s.set_roots([0], [root])
        trees.append((s, rng))
    (one, rng_one), (batched, rng_batched) = trees
    one.search([0], sims)
    batched.root_prior[0] = batched.prior[0, 0]
    for _ in range(sims):
        batched._wave(np.array([0]))
    assert one.stats["waves"] == batched.stats["waves"] == sims
    n = int(one.n_nodes[0])
    assert n == batched.n_nodes[0] and n > 1
    if side == 4:
        assert (one.visits[0, :n][one.terminal[0, :n]] > 1).any(), "no terminal re-visit was exercised"
    for name in ("visits", "value_sum", "terminal", "returns", "prior", "children"):
        assert np.array_equal(getattr(one, name)[0, :n], getattr(batched, name)[0, :n]), name
    assert rng_one.random() == rng_batched.random()
    check_invariants(one, 0)


class ChainEnv(gym.Env):
    """Pick ``n`` digits; reward 1 only for the target sequence (no search protocol: deep-copy fallback)."""

    def __init__(self, target=(2, 0, 3, 1)):
        self.target = tuple(target)
        self.action_space = spaces.Discrete(4)
        self.observation_space = spaces.Box(0, 4, (len(target),), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.seq = []
        return self._obs(), {}

    def _obs(self):
        o = np.zeros(len(self.target), np.float32)
        o[: len(self.seq)] = np.array(self.seq) + 1
        return o

    def step(self, a):
        self.seq.append(int(a))
        done = len(self.seq) == len(self.target)
        return self._obs(), float(done and tuple(self.seq) == self.target), done, False, {}


def test_deepcopy_fallback_solves_chain():
    env = ChainEnv()
    sim = as_simulator(env)
    assert isinstance(sim, DeepCopySimulator)
    sim.reset(seed=0)
    search = plain_search(sim, 1, c_puct=1.0)
    game = play_games(search, sim, [sim.get_state()], n_simulations=200).games[0]
    assert tuple(game.moves) == env.target and game.episode_return == 1.0


class MaskedObsEnv(gym.Env):
    """Dict observations carrying ``action_mask`` and no ``action_masks()`` method: only action 1 is ever legal."""

    def __init__(self):
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Dict({"action_mask": spaces.MultiBinary(3)})

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return {"action_mask": np.array([0, 1, 0], np.int8)}, {}

    def step(self, a):
        assert a == 1, "an action outside the observation's mask was played"
        self.t += 1
        return {"action_mask": np.array([0, 1, 0], np.int8)}, 1.0, self.t == 3, False, {}


def test_deepcopy_simulator_reads_the_observation_mask_at_roots_and_leaves():
    sim = as_simulator(MaskedObsEnv())
    sim.reset(seed=0)
    assert sim.action_masks().tolist() == [False, True, False]
    game = play_games(plain_search(sim, 1), sim, [sim.get_state()], n_simulations=10).games[0]
    assert game.moves == [1, 1, 1]


def test_as_simulator_rejects_continuous_actions():
    with pytest.raises(TypeError, match="Discrete"):
        as_simulator(gym.make("Pendulum-v1"))


@pytest.mark.parametrize(
    "returns,threshold,max_reward,expected",
    [
        ([0.5, 0.8, 0.9], 0.8, None, [-1.0, 0.0, 1.0]),  # tie inside search: expected value 0
        ([1.0, 0.8], 1.0, 1.0, [1.0, -1.0]),  # eq. 2: r = 1 always wins
        ([0.3, 0.7], float("nan"), 1.0, [0.3, 0.7]),  # Rank-Free: raw returns
    ],
)
def test_ranked_values(returns, threshold, max_reward, expected):
    np.testing.assert_allclose(ranked_values(np.array(returns), threshold=threshold, max_reward=max_reward), expected)


@pytest.mark.parametrize("temperature", [0.0, 0.05, 1.0, 2.0])
def test_visit_policy(temperature):
    counts = np.array([[0, 10, 30, 0], [5, 5, 0, 0]])
    pi = visit_policy(counts, temperature)
    np.testing.assert_allclose(pi.sum(axis=1), 1.0)
    assert np.all(pi[counts == 0] == 0)
    assert pi[0].argmax() == 2
    if temperature == 0:
        assert pi[1].tolist() == [1.0, 0.0, 0.0, 0.0]

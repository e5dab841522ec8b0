"""Gumbel AlphaZero search (sb3_r2/search/gumbel.py through BatchedMCTS): sequential halving, the considered
actions, the policy-improvement property, optimality on tiny instances, determinism, batched = one tree."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.search.gumbel import (
    completed_q,
    gumbel_interior_selection,
    gumbel_root_selection,
    masked_logits,
    policy_improvement,
    sequence_of_considered_visits,
    sigma_q,
)
from sb3_r2.search.mcts import BatchedMCTS, make_search, visit_policy


def identity(r):
    return np.asarray(r, dtype=np.float64)


def feature_evaluator(obs, states, returns, masks):
    """Deterministic row-wise priors and values from the candidates' features (no batch effects)."""
    feats = np.stack([np.asarray(o["actions"], dtype=np.float64) for o in obs])  # (n, K, F)
    logits = np.sin(3.0 * feats.sum(axis=2))
    p = np.where(masks, np.exp(logits), 0.0)
    values = np.tanh(feats.mean(axis=(1, 2)) - 0.5)
    return p / p.sum(axis=1, keepdims=True), values


def start_states(dim: int, n_items: int, count: int, side: int = 10) -> tuple[BinPackEnv, list]:
    env = BinPackEnv(dim=dim, n_items=n_items)
    states = []
    for k in range(count):
        env.reset(options={"items": generate(dim, n_items, side, np.random.default_rng(40 + k))})
        states.append(env.get_state())
    return env, states


def gumbel_search(env, n_trees: int, *, evaluate=feature_evaluator, seed: int = 0, **kwargs) -> BatchedMCTS:
    return make_search(
        env,
        evaluate,
        identity,
        kind="gumbel",
        n_trees=n_trees,
        n_actions=env.action_space.n,
        rng=np.random.default_rng(seed),
        **kwargs,
    )


def best_return(env: BinPackEnv, state) -> float:
    """Exhaustive optimum from ``state`` (tiny instances only; the reward comes at the end)."""
    env.set_state(state)
    best = 0.0
    for a in np.flatnonzero(env.action_masks()):
        env.set_state(state)
        _, r, done, _, _ = env.step(int(a))
        best = max(best, r if done else best_return(env, env.get_state()))
    return best


@pytest.mark.parametrize(
    "m,n,expected",
    [
        (4, 8, (0, 0, 0, 0, 1, 1, 2, 2)),
        (1, 4, (0, 1, 2, 3)),
        (2, 5, (0, 0, 1, 1, 2)),
        (3, 4, (0, 0, 0, 1)),
        (16, 4, (0, 0, 0, 0)),
    ],
)
def test_sequence_of_considered_visits(m, n, expected):
    assert sequence_of_considered_visits(m, n) == expected


@pytest.mark.parametrize("dim,n_items", [(2, 6), (3, 5)])
@pytest.mark.parametrize("add_noise", [False, True])
def test_every_legal_root_action_is_visited_when_the_budget_allows(dim, n_items, add_noise):
    env, states = start_states(dim, n_items, 3)
    search = gumbel_search(env, 3, max_considered_actions=env.action_space.n)
    search.set_roots(range(3), states)
    legal = search.prior[:3, 0] >= 0
    n_sims = int(legal.sum(axis=1).max()) + 2
    out = search.search(range(3), n_sims, add_noise=add_noise)
    assert np.all(out.visit_counts[legal] > 0)
    assert np.all(out.visit_counts[~legal] == 0)
    assert np.all(out.q_values[~legal] == -np.inf) and np.all(np.isfinite(out.q_values[legal]))


@pytest.mark.parametrize("n_sims,m", [(1, 16), (7, 4), (16, 16), (50, 16), (33, 3), (20, 1)])
def test_sequential_halving_spends_exactly_the_budget_and_follows_its_schedule(n_sims, m):
    env, states = start_states(2, 8, 2)
    search = gumbel_search(env, 2, max_considered_actions=m)
    search.set_roots([0, 1], states)
    for move in range(2):
        before = search.visits[[0, 1], 0].copy()
        out = search.search([0, 1], n_sims, add_noise=True)
        assert np.array_equal(search.visits[[0, 1], 0] - before, [n_sims, n_sims])
        assert np.array_equal(search.call_visits[[0, 1]].sum(axis=1), [n_sims, n_sims])
        for t in (0, 1):
            considered = search.root_considered[t]
            assert considered.sum() == min(m, int((search.prior[t, 0] >= 0).sum()))
            assert np.all(search.call_visits[t][~considered] == 0)
            # the schedule's value v at a simulation means: an action with v visits gets one more, so the i-th most
            # visited considered action ends with as many visits as there are values v scheduled more than i times
            per_value = Counter(sequence_of_considered_visits(int(considered.sum()), n_sims))
            expected = [sum(c > i for c in per_value.values()) for i in range(int(considered.sum()))]
            assert sorted(search.call_visits[t][considered].tolist(), reverse=True) == expected
            assert out.visit_counts[t].sum() == search.visits[t, 0] - 1
        if move == 0:  # tree reuse: the statistics stay, the schedule restarts
            a = [int(x) for x in out.selected_action]
            assert all(search.reroot(t, a[t]) for t in (0, 1))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_improved_policy_has_at_least_the_priors_expected_completed_q(k, seed):
    """Policy improvement (Danihelka et al., sec. 4): E_{pi'}[completed q] >= E_{prior}[completed q] on any fixed node."""
    rng = np.random.default_rng(seed)
    legal = rng.random((4, k)) < 0.7
    legal[:, 0] = True
    p = np.where(legal, rng.dirichlet(np.ones(k), size=4) * (rng.random((4, k)) > 0.1), 0.0)
    p = np.where(
        p.sum(axis=1, keepdims=True) > 0,
        p / np.maximum(p.sum(axis=1, keepdims=True), 1e-300),
        legal / legal.sum(1, keepdims=True),
    )
    prior = np.where(legal, p, -1.0)
    visits = np.where(legal, rng.integers(0, 5, (4, k)) * (rng.random((4, k)) < 0.6), 0)
    q = rng.uniform(-1, 1, (4, k))
    raw = rng.uniform(-1, 1, 4)
    cq = completed_q(q=q, child_visits=visits, prior=prior, raw_value=raw)
    improved = policy_improvement(masked_logits(prior), sigma_q(q=q, child_visits=visits, prior=prior, raw_value=raw))
    assert np.all(np.isfinite(improved)) and np.allclose(improved.sum(axis=1), 1.0) and np.all(improved[~legal] == 0)
    # sigma as mctx writes it: (c_visit + max N) * c_scale * (cq - min) / max(max - min, 1e-8), min and max over legal actions
    lo = np.where(legal, cq, np.inf).min(axis=1, keepdims=True)
    hi = np.where(legal, cq, -np.inf).max(axis=1, keepdims=True)
    ref = (50.0 + visits.max(axis=1, keepdims=True)) * 1.0 * (np.where(legal, cq, lo) - lo) / np.maximum(hi - lo, 1e-8)
    np.testing.assert_allclose(sigma_q(q=q, child_visits=visits, prior=prior, raw_value=raw), ref, rtol=1e-12, atol=1e-9)
    base = np.maximum(prior, 0.0)
    safe = np.where(legal, cq, 0.0)
    assert np.all((improved * safe).sum(axis=1) >= (base * safe).sum(axis=1) - 1e-9)


def test_selection_numerics_one_legal_action_zero_prior_and_illegal_actions():
    prior = np.array([[-1.0, 1.0, -1.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]])
    visits = np.array([[0, 0, 0], [3, 0, 0], [0, 0, 0]])
    q = np.array([[0.0, 0.0, 0.0], [0.9, 0.0, 0.0], [0.0, 0.0, 0.0]])
    raw = np.zeros(3)
    for a in (
        gumbel_interior_selection(prior=prior, q=q, child_visits=visits, raw_value=raw),
        gumbel_root_selection(
            prior=prior,
            q=q,
            child_visits=visits,
            raw_value=raw,
            gumbel=np.zeros((3, 3)),
            considered=prior >= 0,
            considered_visit=np.zeros(3, np.int64),
            call_visits=np.zeros((3, 3), np.int64),
        ),
    ):
        assert a[0] == 1  # the only legal action
        assert np.all(prior[np.arange(3), a] >= 0)
    sig = sigma_q(q=q, child_visits=visits, prior=prior, raw_value=raw)
    pi = policy_improvement(masked_logits(prior), sig)
    assert np.all(np.isfinite(pi)) and np.allclose(pi.sum(axis=1), 1.0) and np.all(pi[prior < 0] == 0)


class OneMoveEnv:
    """Searchable toy env: three steps, and only action 1 is ever legal (states are the step counts)."""

    def __init__(self) -> None:
        self.t = 0

    def get_state(self) -> int:
        return self.t

    def set_state(self, state: int) -> None:
        self.t = state

    def action_masks(self) -> np.ndarray:
        return np.array([False, True, False])

    def observe(self) -> dict:
        return {"actions": np.full((3, 2), float(self.t)), "action_mask": self.action_masks()}

    def step(self, action: int):
        assert action == 1, "an illegal action was played"
        self.t += 1
        return self.observe(), float(self.t == 3), self.t == 3, False, {}


@pytest.mark.parametrize("add_noise", [False, True])
def test_one_legal_action_spends_the_budget_on_it_without_nans(add_noise):
    env = OneMoveEnv()
    search = make_search(env, feature_evaluator, identity, kind="gumbel", n_trees=1, n_actions=3, rng=np.random.default_rng(0))
    search.set_roots([0], [0])
    out = search.search([0], 7, add_noise=add_noise)
    assert out.selected_action[0] == 1 and out.visit_counts[0].tolist() == [0, 7, 0]
    assert out.policy_target[0].tolist() == [0.0, 1.0, 0.0] and np.isfinite(out.q_values[0, 1])
    assert np.all(np.isfinite(search.value_sum[0, : search.n_nodes[0]]))


def exact_evaluator(dim: int, n_items: int):
    """Uniform priors and the exhaustive optimum as the value (an oracle network)."""
    env = BinPackEnv(dim=dim, n_items=n_items)

    def evaluate(obs, states, returns, masks):
        return masks / masks.sum(axis=1, keepdims=True), np.array([best_return(env, s) for s in states])

    return evaluate


@pytest.mark.parametrize("dim,seed", [(2, 1), (2, 7), (3, 3), (3, 11)])
@pytest.mark.parametrize("sims_per_action", [1, 4])
def test_gumbel_first_move_is_optimal_with_an_exact_evaluator(dim, seed, sims_per_action):
    env = BinPackEnv(dim=dim, n_items=3)
    env.reset(options={"items": generate(dim, 3, 4, np.random.default_rng(seed))})
    root = env.get_state()
    legal = np.flatnonzero(env.action_masks())
    after = {}
    for a in legal:
        env.set_state(root)
        _, r, done, _, _ = env.step(int(a))
        after[int(a)] = r if done else best_return(BinPackEnv(dim=dim, n_items=3), env.get_state())
    search = gumbel_search(env, 1, evaluate=exact_evaluator(dim, 3))
    search.set_roots([0], [root])
    out = search.search([0], sims_per_action * len(legal))
    assert after[int(out.selected_action[0])] == pytest.approx(max(after.values()))


def run_twice(seed: int, add_noise: bool):
    env, states = start_states(2, 8, 2)
    search = gumbel_search(env, 2, seed=seed, max_considered_actions=4)
    search.set_roots([0, 1], states)
    return search.search([0, 1], 12, add_noise=add_noise), search


def test_gumbel_search_is_deterministic_given_its_seed():
    (a, sa), (b, sb) = run_twice(3, True), run_twice(3, True)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert np.array_equal(sa.root_gumbel, sb.root_gumbel)
    (c, sc) = run_twice(4, True)
    assert not np.array_equal(sa.root_gumbel, sc.root_gumbel)
    # without noise g = 0: the seed does not matter, and the considered actions are the top-m priors
    (d, sd), (e, _) = run_twice(3, False), run_twice(4, False)
    for x, y in zip(d, e):
        assert np.array_equal(x, y)
    assert np.all(sd.root_gumbel == 0)
    for t in (0, 1):
        p = sd.prior[t, 0]
        top = np.sort(np.argsort(-np.where(p >= 0, p, -np.inf), kind="stable")[:4])
        assert np.array_equal(np.flatnonzero(sd.root_considered[t]), top)


@pytest.mark.parametrize("add_noise", [False, True])
def test_one_tree_descent_builds_the_batched_waves_tree(add_noise):
    env, states = start_states(3, 6, 1)
    built = []
    for fast in (True, False):
        search = gumbel_search(env, 1, seed=9)
        search.one_tree_path = fast
        search.set_roots([0], states)
        out = search.search([0], 40, add_noise=add_noise)
        a = int(out.selected_action[0])
        assert search.reroot(0, a)
        out2 = search.search([0], 25, add_noise=add_noise)
        built.append((search, out, out2))
    (one, o1, p1), (batched, o2, p2) = built
    n = int(one.n_nodes[0])
    assert n == batched.n_nodes[0] and n > 1
    for name in ("visits", "value_sum", "raw_value", "terminal", "returns", "prior", "children"):
        assert np.array_equal(getattr(one, name)[0, :n], getattr(batched, name)[0, :n]), name
    for x, y in zip(o1 + p1, o2 + p2):
        assert np.array_equal(x, y)


def test_batched_trees_equal_trees_searched_one_at_a_time():
    """B trees in one batch draw their Gumbel noise as one (B, K) block, the same stream as B one-tree searches in order."""
    env, states = start_states(2, 7, 3)
    together = gumbel_search(env, 3, seed=2)
    together.set_roots(range(3), states)
    out = together.search(range(3), 20, add_noise=True)
    alone = gumbel_search(env, 3, seed=2)
    alone.set_roots(range(3), states)
    for t in range(3):
        row = alone.search([t], 20, add_noise=True)
        for x, y in zip(out, row):
            assert np.array_equal(x[t], y[0])
        n = int(alone.n_nodes[t])
        for name in ("visits", "value_sum", "prior", "children"):
            assert np.array_equal(getattr(together, name)[t, :n], getattr(alone, name)[t, :n]), name


@pytest.mark.parametrize("kind", ["puct", "gumbel"])
def test_search_output_contract(kind):
    env, states = start_states(2, 6, 3)
    search = make_search(
        env, feature_evaluator, identity, kind=kind, n_trees=3, n_actions=env.action_space.n, rng=np.random.default_rng(0)
    )
    search.set_roots(range(3), states)
    out = search.search(range(3), 10, add_noise=True)
    legal = search.prior[:3, 0] >= 0
    assert out.visit_counts.dtype == np.int64 and out.selected_action.dtype == np.int64
    assert out.visit_counts.shape == out.q_values.shape == out.policy_target.shape == (3, env.action_space.n)
    np.testing.assert_allclose(out.policy_target.sum(axis=1), 1.0)
    assert np.all(out.policy_target[~legal] == 0) and np.all(legal[np.arange(3), out.selected_action])
    np.testing.assert_allclose(out.root_value, search.value_sum[:3, 0] / search.visits[:3, 0])
    if kind == "puct":
        assert np.array_equal(out.policy_target, visit_policy(out.visit_counts))
        assert np.array_equal(out.selected_action, out.visit_counts.argmax(axis=1))
    else:
        top = out.visit_counts.max(axis=1)  # fresh trees: this call's visits are all the visits
        assert np.all(out.visit_counts[np.arange(3), out.selected_action] == top)


def test_make_search_rejects_an_unknown_kind():
    env, _ = start_states(2, 4, 1)
    with pytest.raises(ValueError, match="search kind must be one of puct, gumbel"):
        make_search(env, feature_evaluator, identity, kind="ucb", n_trees=1, n_actions=env.action_space.n)

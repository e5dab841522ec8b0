"""The game driver (sb3_r2/search/game_driver.py): records, hooks and stopping, the pool of games, move choosers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import check_packing, packing_reward
from sb3_r2.search.game_driver import (
    Move,
    most_visited,
    play_games,
    sample_visits,
    selected_action,
    trim,
)
from sb3_r2.search.mcts import SearchOutput, make_search, random_rollout_evaluator


def identity(r):
    return np.asarray(r, dtype=np.float64)


def plain_search(env: BinPackEnv, n_trees: int, seed: int = 0):
    """Plain MCTS (no network: fast and deterministic per seed) over ``n_trees`` trees."""
    rng = np.random.default_rng(seed)
    rollout = BinPackEnv(dim=env.dim, n_items=env.n_items)
    evaluate = random_rollout_evaluator(rollout, identity, rng)
    return make_search(env, evaluate, identity, n_trees=n_trees, n_actions=env.action_space.n, dirichlet_fraction=0.0, rng=rng)


def start_states(env: BinPackEnv, sizes, seed: int = 0) -> tuple[list, list[np.ndarray]]:
    """Start states of instances with ``sizes`` items each, and their items."""
    rng = np.random.default_rng(seed)
    states, items = [], []
    for n in sizes:
        it = generate(env.dim, n, 6, rng)
        env.reset(options={"items": it})
        states.append(env.get_state())
        items.append(it)
    return states, items


@pytest.mark.parametrize("dim", [2, 3])
def test_records_are_consistent_and_replay_to_the_same_packing(dim):
    env = BinPackEnv(dim=dim, n_items=5)
    states, items = start_states(env, [5, 3, 4, 5], seed=dim)
    rewards: dict[int, list[float]] = {}

    def on_move(move: Move) -> None:
        rewards.setdefault(move.game, []).append(move.reward)

    played = play_games(plain_search(env, 3), env, states, n_simulations=12, record=True, on_move=on_move)
    assert not played.stopped and [g.game for g in played.games] == [0, 1, 2, 3]
    for g, it in zip(played.games, items):
        assert g.length == len(g.moves) == len(g.observations) == len(g.masks) == len(g.policy_targets) == len(it)
        for obs, mask, pi in zip(g.observations, g.masks, g.policy_targets):
            assert obs.dtype == np.float32 and obs.ndim == 2 and obs.shape[0] == len(mask) == len(pi)
            assert mask[-1], "not trimmed after the last valid candidate"
            assert pi.dtype == np.float32 and pi.sum() == pytest.approx(1.0, abs=1e-6) and np.all(pi[~mask] == 0)
        assert g.episode_return == pytest.approx(sum(rewards[g.game]))
        env.set_state(g.state)
        pos, size = env.packing()
        assert not check_packing(it, pos, size)
        assert g.episode_return == pytest.approx(packing_reward(it, pos, size))
        assert g.info["reward"] == pytest.approx(g.episode_return)
        # the moves replayed from the start reach the same final packing
        obs, _ = env.reset(options={"items": it})
        for t, a in enumerate(g.moves):
            m = trim(obs["action_mask"])
            np.testing.assert_array_equal(g.observations[t], obs["actions"][:m])
            obs, *_ = env.step(a)
        np.testing.assert_array_equal(env.packing()[0], pos)


def test_without_record_the_per_move_lists_stay_empty():
    env = BinPackEnv(dim=2, n_items=4)
    states, _ = start_states(env, [4, 4])
    games = play_games(plain_search(env, 2), env, states, n_simulations=4).games
    assert all(g.length == 4 and not g.observations and not g.masks and not g.policy_targets for g in games)


@pytest.mark.parametrize("stop_at", [1, 4, 9])
def test_on_move_returning_false_stops_at_once(stop_at):
    env = BinPackEnv(dim=2, n_items=4)
    states, _ = start_states(env, [4, 4, 4])
    seen: list[Move] = []

    def on_move(move: Move) -> bool:
        seen.append(move)
        return len(seen) < stop_at

    played = play_games(plain_search(env, 3), env, states, n_simulations=4, on_move=on_move)
    assert played.stopped and len(seen) == stop_at
    assert len(played.games) == sum(m.done for m in seen)


def test_on_game_returning_false_stops_before_that_moves_hook():
    env = BinPackEnv(dim=2, n_items=4)
    states, _ = start_states(env, [4, 2, 4])
    moves: list[Move] = []
    played = play_games(
        plain_search(env, 3), env, states, n_simulations=4, on_move=moves.append, on_game=lambda g: False
    )
    assert played.stopped and [g.game for g in played.games] == [1]  # the 2-item game ends first
    assert not any(m.done for m in moves)


def test_on_game_runs_before_on_move_and_shares_the_info():
    env = BinPackEnv(dim=2, n_items=3)
    states, _ = start_states(env, [3, 3])
    events: list[tuple[str, int]] = []

    def on_game(g):
        g.info["mark"] = g.game
        events.append(("game", g.game))

    def on_move(m: Move):
        if m.done:
            assert m.info["mark"] == m.game
            events.append(("move", m.game))

    play_games(plain_search(env, 2), env, states, n_simulations=4, on_move=on_move, on_game=on_game)
    assert events == [("game", 0), ("move", 0), ("game", 1), ("move", 1)]


def test_a_callable_start_needs_n_games():
    env = BinPackEnv(dim=2, n_items=3)
    with pytest.raises(ValueError, match="n_games"):
        play_games(plain_search(env, 2), env, lambda: None, n_simulations=2)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n_trees=st.integers(1, 4),
    n_games=st.integers(1, 7),
    sizes=st.lists(st.integers(1, 4), min_size=7, max_size=7),
    seed=st.integers(0, 2**16),
)
def test_the_pool_starts_exactly_n_games_and_reports_them_in_finishing_order(n_trees, n_games, sizes, seed):
    """A freed tree takes the next game until ``n_games`` were started; ``on_game`` sees each game as it ends
    (the order self-play ranks them in), the result lists them in start order."""
    env = BinPackEnv(dim=2, n_items=4)
    pool, _ = start_states(env, sizes, seed=seed)
    calls = []

    def start():
        calls.append(len(calls))
        return pool[len(calls) - 1]

    finished_by_move: list[int] = []
    finished_by_hook: list[int] = []
    peak = 0

    def on_move(m: Move) -> None:
        nonlocal peak
        peak = max(peak, len(calls) - len(finished_by_move))  # games in flight (this one still counted)
        if m.done:
            finished_by_move.append(m.game)

    played = play_games(
        plain_search(env, n_trees, seed),
        env,
        start,
        n_simulations=3,
        n_games=n_games,
        on_move=on_move,
        on_game=lambda g: finished_by_hook.append(g.game),
    )
    assert len(calls) == n_games and not played.stopped
    assert [g.game for g in played.games] == list(range(n_games))
    assert [g.length for g in played.games] == sizes[:n_games]
    assert finished_by_hook == finished_by_move and sorted(finished_by_hook) == list(range(n_games))
    assert peak == min(n_trees, n_games)
    # lockstep: of the games started together, the shorter ends first (equal lengths: in tree order)
    ends = {g: k for k, g in enumerate(finished_by_hook)}
    first = range(min(n_trees, n_games))
    for a in first:
        for b in first:
            if (sizes[a], a) < (sizes[b], b):
                assert ends[a] < ends[b]


def test_a_list_longer_than_the_trees_is_played_through_the_pool():
    env = BinPackEnv(dim=2, n_items=4)
    states, _ = start_states(env, [4, 1, 3, 2, 4])
    games = play_games(plain_search(env, 2), env, states, n_simulations=3).games
    assert [g.length for g in games] == [4, 1, 3, 2, 4]
    assert len(play_games(plain_search(env, 2), env, states, n_simulations=3, n_games=3).games) == 3


def _output(counts) -> SearchOutput:
    counts = np.asarray(counts, dtype=np.int64)
    pi = counts / counts.sum(1, keepdims=True)
    return SearchOutput(counts, np.zeros(counts.shape), pi, np.zeros(len(counts)), counts[:, ::-1].argmax(1))


def test_move_choosers():
    out = _output([[1, 5, 5, 0], [0, 0, 2, 1]])
    assert [most_visited(out, r, 0) for r in range(2)] == [1, 2]
    assert [selected_action(out, r, 0) for r in range(2)] == [int(x) for x in out.selected_action]
    greedy = sample_visits(np.random.default_rng(0), 0.0)
    assert [greedy(out, r, 0) for r in range(2)] == [1, 2]
    taus = []

    def schedule(t):
        taus.append(t)
        return 1.0

    rng = np.random.default_rng(3)
    draws = [sample_visits(rng, schedule)(out, 0, t) for t in range(200)]
    assert taus == list(range(200)) and set(draws) == {0, 1, 2}  # never the unvisited action 3
    assert 0 < draws.count(0) < draws.count(1)
    # the same draws as the self-play code before the driver: rng.choice on the visit policy
    ref = np.random.default_rng(3)
    assert draws == [int(ref.choice(4, p=np.array([1, 5, 5, 0]) / 11)) for _ in range(200)]


def test_same_seed_same_games():
    env = BinPackEnv(dim=3, n_items=4)
    states, _ = start_states(env, [4, 4, 3])
    runs = [
        play_games(plain_search(env, 3, seed=9), env, states, n_simulations=6, record=True, choose=most_visited).games
        for _ in range(2)
    ]
    for a, b in zip(*runs):
        assert a.moves == b.moves and a.episode_return == b.episode_return
        for x, y in zip(a.policy_targets, b.policy_targets):
            np.testing.assert_array_equal(x, y)

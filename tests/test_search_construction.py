"""How a search is built (sb3_r2/search/mcts.py ``make_search``, sb3_r2/search/selection.py): complete in one call
(selection, roll-outs mixed into the leaf values, incumbent), each kind with its own settings and its own move rule."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.search.game_driver import play_games
from sb3_r2.search.gumbel import gumbel
from sb3_r2.search.leaf_mixing import mixed_evaluator
from sb3_r2.search.mcts import SearchOutput, make_search
from sb3_r2.search.selection import SEARCH_KINDS, SEARCH_SETTINGS, puct, sample_visits, selected_action
from sb3_r2.search.simulators import network_evaluator


def identity(r):
    return np.asarray(r, dtype=np.float64)


def feature_evaluator(obs, states, returns, masks):
    """Deterministic row-wise priors and values from the candidates' features."""
    feats = np.stack([np.asarray(o["actions"], dtype=np.float64) for o in obs])
    p = np.where(masks, np.exp(np.sin(3.0 * feats.sum(axis=2))), 0.0)
    return p / p.sum(axis=1, keepdims=True), np.tanh(feats.mean(axis=(1, 2)) - 0.5)


def last_item_rollout(states, returns):
    """A roll-out stand-in: the final return grows with the items placed so far (deterministic)."""
    return np.asarray(returns, np.float64) + np.array([float(np.sum(s.placed)) / 10 for s in states])


def start(dim: int = 2, n: int = 5, seed: int = 3) -> tuple[BinPackEnv, object]:
    env = BinPackEnv(dim=dim, n_items=n)
    env.reset(options={"items": generate(dim, n, 10, np.random.default_rng(seed))})
    return env, env.get_state()


def test_every_kind_has_its_settings_and_they_are_its_factory_arguments():
    assert set(SEARCH_SETTINGS) == set(SEARCH_KINDS)
    for kind, factory in (("puct", puct), ("gumbel", gumbel)):
        assert set(SEARCH_SETTINGS[kind]) == set(inspect.signature(factory).parameters)
        assert set(SEARCH_SETTINGS[kind]) <= set(inspect.signature(make_search).parameters)


@pytest.mark.parametrize("kind", SEARCH_KINDS)
def test_make_search_builds_the_kind_asked_for(kind):
    env, _ = start()
    search = make_search(env, feature_evaluator, identity, kind=kind, n_trees=1, n_actions=env.action_space.n)
    assert search.selection.name == kind


def test_an_unknown_kind_is_refused_in_one_line():
    env, _ = start()
    with pytest.raises(ValueError, match="search kind must be one of puct, gumbel, got 'mcts'"):
        make_search(env, feature_evaluator, identity, kind="mcts", n_trees=1, n_actions=env.action_space.n)


def _output(visits: list[int], selected: int) -> SearchOutput:
    v = np.array([visits], np.int64)
    return SearchOutput(v, np.zeros(v.shape), v / v.sum(), np.zeros(1), np.array([selected], np.int64))


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_the_puct_move_rule_samples_the_visit_counts_and_gumbel_plays_its_choice(seed):
    out = _output([3, 0, 5, 2], selected=0)
    rule = puct().move_rule(np.random.default_rng(seed), 1.0)
    ref = sample_visits(np.random.default_rng(seed), 1.0)
    assert [rule(out, 0, t) for t in range(20)] == [ref(out, 0, t) for t in range(20)]
    assert puct().move_rule(np.random.default_rng(seed), 0.0)(out, 0, 0) == 2  # tau 0: the most visited
    assert gumbel().move_rule(np.random.default_rng(seed), 1.0) is selected_action
    assert gumbel().move_rule(np.random.default_rng(seed), 1.0)(out, 0, 0) == 0


@pytest.mark.parametrize("kind", SEARCH_KINDS)
@pytest.mark.parametrize("mix", [0.25, 1.0])
def test_a_search_built_with_roll_outs_plays_as_one_whose_evaluator_mixes_them(kind, mix):
    """``make_search(rollout=, rollout_mix=)`` is the search whose evaluator is :func:`mixed_evaluator`'s."""
    env, state = start()
    k = env.action_space.n
    calls: list[int] = []

    def counted(states, returns):
        calls.append(len(states))
        return last_item_rollout(states, returns)

    built = make_search(env, feature_evaluator, identity, kind=kind, n_trees=1, n_actions=k, rollout=counted, rollout_mix=mix)
    built_game = play_games(built, env, [state], n_simulations=12).games[0]
    leaves = sum(calls)
    mixed = mixed_evaluator(feature_evaluator, counted, identity, mix)
    by_hand = make_search(env, mixed, identity, kind=kind, n_trees=1, n_actions=k)
    by_hand_game = play_games(by_hand, env, [state], n_simulations=12).games[0]
    assert leaves > 0 and sum(calls) == 2 * leaves  # every leaf rolled out, as many in both
    assert built_game.moves == by_hand_game.moves
    assert built_game.episode_return == by_hand_game.episode_return


def test_no_roll_outs_leave_the_evaluator_alone_and_a_mix_needs_a_roll_out():
    env, _ = start()
    k = env.action_space.n
    search = make_search(env, feature_evaluator, identity, n_trees=1, n_actions=k, rollout=last_item_rollout, rollout_mix=0)
    assert search.evaluate is feature_evaluator
    with pytest.raises(ValueError, match="needs a roll-out policy"):
        make_search(env, feature_evaluator, identity, n_trees=1, n_actions=k, rollout_mix=0.5)
    with pytest.raises(ValueError, match=r"rollout_mix must be a number in \[0, 1\], got 1.5"):
        make_search(env, feature_evaluator, identity, n_trees=1, n_actions=k, rollout=last_item_rollout, rollout_mix=1.5)


def test_the_incumbent_is_asked_for_when_the_search_is_built():
    env, state = start(dim=3, n=5)
    search = make_search(env, feature_evaluator, identity, n_trees=1, n_actions=env.action_space.n, track_incumbent=True)
    game = play_games(search, env, [state], n_simulations=10).games[0]
    assert game.incumbent is not None and game.incumbent[0] >= game.episode_return


class _RecordingPolicy:
    """A stand-in for a set policy: records what it was asked to evaluate."""

    def __init__(self, item_key):
        self.item_key, self.calls = item_key, []

    def evaluate_numpy(self, actions, masks, items=None):
        self.calls.append((actions.shape, None if items is None else items.shape))
        return np.full(masks.shape, 0.5), np.zeros(len(masks))


@pytest.mark.parametrize("item_key", [None, "item_features"])
@pytest.mark.parametrize("n", [1, 3])
def test_the_network_evaluator_batches_the_leaves_and_their_items(item_key, n):
    policy = _RecordingPolicy(item_key)
    obs = [{"actions": np.zeros((4, 10)), "action_mask": np.ones(4, bool), "item_features": np.zeros((5, 3))}] * n
    priors, values = network_evaluator(policy)(obs, [None] * n, np.zeros(n), np.ones((n, 4), bool))
    assert priors.shape == (n, 4) and values.shape == (n,)
    assert policy.calls == [((n, 4, 10), None if item_key is None else (n, 5, 3))]

"""Inputs that were silently accepted: a bool action, tampered states (a reward from impossible positions, an ideal
cost of 0) and replay arrays whose policies are not distributions over the legal candidates."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest

from sb3_r2.envs import BinPack2DEnv, BinPack3DEnv
from sb3_r2.envs.tsp import TSPEnv
from sb3_r2.r2zero.game_replay import GameReplay


def first_legal(env) -> int:
    return int(np.flatnonzero(env.action_masks())[0])


@pytest.mark.parametrize("make", [lambda: BinPack2DEnv(n_items=3), lambda: TSPEnv(n_cities=4)], ids=["binpack", "tsp"])
@pytest.mark.parametrize("action", [True, False, np.True_, np.array([True])])
def test_a_bool_is_not_an_action(make, action):
    env = make()
    env.reset(seed=0)
    before = env.get_state()
    with pytest.raises(ValueError, match="action must be an integer"):
        env.step(action)
    assert env.get_state() is before


def last_move_state(env):
    env.reset(seed=0)
    n = len(env.get_state().inst.items)
    for _ in range(n - 1):
        env.step(first_legal(env))
    return env.get_state()


@pytest.mark.parametrize("make", [lambda: BinPack2DEnv(n_items=4), lambda: BinPack3DEnv(n_items=4)], ids=["2d", "3d"])
@pytest.mark.parametrize("where", ["pos", "size"])
def test_impossible_positions_give_no_reward(make, where):
    env = make()
    s = last_move_state(env)
    k = int(np.flatnonzero(s.placed)[0])
    arr = getattr(s, where).copy()
    arr[k, 0] = 2**62
    bad = s._replace(**{where: arr})
    env.set_state(bad)  # O(1): values are checked where a reward is computed from them
    with pytest.raises(ValueError, match="beyond any packing of its items"):
        env.step(first_legal(env))
    with pytest.raises(ValueError, match="beyond any packing of its items"):
        env.random_playout(bad, np.random.default_rng(0))


def test_negative_positions_give_no_reward():
    env = BinPack2DEnv(n_items=4)
    s = last_move_state(env)
    pos = s.pos.copy()
    pos[int(np.flatnonzero(s.placed)[0])] = -5
    env.set_state(s._replace(pos=pos))
    with pytest.raises(ValueError, match="positions outside"):
        env.step(first_legal(env))


@pytest.mark.parametrize(
    "change, match",
    [
        ({"ideal_cost": 0.0}, "ideal cost 0.0 is not that of its items"),
        ({"ideal_cost": 1e-9}, "ideal cost"),
        ({"total_volume": 1e30}, "volumes are not those of its items"),
        ({"scale": float("nan")}, "scale nan"),
        ({"items": np.array([[2**40, 1]] * 4)}, "sides in"),
    ],
)
def test_a_tampered_instance_record_is_refused(change, match):
    env = BinPack2DEnv(n_items=4)
    s = last_move_state(env)
    inst = dataclasses.replace(s.inst, **change)
    with pytest.raises(ValueError, match=match):
        env.set_state(s._replace(inst=inst))


def test_an_untampered_game_still_scores_its_packing():
    env = BinPack3DEnv(n_items=5)
    s = last_move_state(env)
    env.set_state(s)
    *_, done, _, info = env.step(first_legal(env))
    assert done and 0 < info["reward"] <= 1


def replay_bytes(masks, pis) -> io.BytesIO:
    buf = GameReplay(4)
    acts = [np.zeros((len(m), 3), np.float32) for m in masks]
    buf.add_game(acts, [np.asarray(m, bool) for m in masks], [np.asarray(p, np.float32) for p in pis], 1.0)
    out = io.BytesIO()
    buf.save(out)
    out.seek(0)
    return out


@pytest.mark.parametrize(
    "masks, pis, match",
    [
        ([[True, True]], [[1.5, -0.5]], "negative probability"),
        ([[False, False]], [[0.0, 0.0]], "no legal candidate"),
        ([[True, False]], [[0.5, 0.5]], "illegal candidate"),
        ([[True, True], [True]], [[0.5, 0.5], [0.2]], "the policy of move 1 sums to 0.2"),
    ],
)
def test_a_replay_whose_policies_are_not_distributions_is_refused(masks, pis, match):
    with pytest.raises(ValueError, match=match):
        GameReplay.load(replay_bytes(masks, pis))


def test_a_replay_of_distributions_over_the_legal_candidates_loads():
    back = GameReplay.load(replay_bytes([[True, False, True], [True]], [[0.25, 0.0, 0.75], [1.0]]))
    assert len(back) == 2

"""The self-play levers of a faster learner (sb3_r2.r2zero.selfplay_levers): expert self-play's mixed leaf values and
incumbent buffer, mirrored states and their candidates, self-competition against the instance's greedy play, the
worker chunk size, and every lever's setting saved with the model."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stable_baselines3.common.callbacks import BaseCallback

from sb3_r2 import R2Zero
from sb3_r2.baselines.rollouts import make_rollout
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.geometry import candidate_placements
from sb3_r2.r2zero.selfplay_levers import MIRRORS, _carry_policy, greedy_return, mirror_state, mirrored_moves
from sb3_r2.search.simulators import network_evaluator

th.set_num_threads(1)

TINY = {
    "n_simulations": 6,
    "episodes_per_iteration": 4,
    "n_parallel_games": 2,
    "gradient_steps": 2,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
    "seed": 0,
    "device": "cpu",
}


def tiny(dim: int = 3, n_items: int = 5, **kwargs) -> R2Zero:
    env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=n_items, side=10)
    return R2Zero("SetPolicy", env, selfplay_rollout=functools.partial(make_rollout, "ep", dim), **{**TINY, **kwargs})


class Infos(BaseCallback):
    """The info of every finished game."""

    def __init__(self) -> None:
        super().__init__()
        self.infos: list[dict] = []

    def _on_step(self) -> bool:
        if self.locals["dones"][0]:
            self.infos.append(self.locals["infos"][0])
        return True


def played_state(dim: int, seed: int, moves: list[int], n_items: int = 8) -> tuple[BinPackEnv, object]:
    """An env (no pruning) after playing ``moves`` (each taken modulo the legal count) from a generated instance."""
    env = BinPackEnv(dim=dim, n_items=n_items, side=10, max_candidates=100_000)
    env.reset(seed=seed)
    for a in moves[: n_items - 1]:
        env.step(a % len(env.get_state().cand_row))
    return env, env.get_state()


def by_hand(state, axes) -> np.ndarray:
    """The placed items' internal positions mirrored inside the extents, computed here from the packing."""
    pos = state.pos.copy()
    for ax in axes:
        for i in np.flatnonzero(state.placed):
            pos[i, ax] = state.extents[ax] - state.pos[i, ax] - state.size[i, ax]
    return pos


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.sampled_from([2, 3]), seed=st.integers(0, 10_000), moves=st.lists(st.integers(0, 10_000), min_size=1, max_size=7)
)
def test_mirrored_state_candidates_are_the_envs_candidates_of_the_mirrored_packing(dim, seed, moves):
    env, state = played_state(dim, seed, moves)
    inst = state.inst
    for axes in MIRRORS[dim]:
        mirrored = mirror_state(env, state, axes)
        pos = by_hand(state, axes)
        np.testing.assert_array_equal(mirrored.pos[state.placed], pos[state.placed])
        # the packing is a packing: same extents, no overlap (the env's own state check), same cost
        np.testing.assert_array_equal((mirrored.pos + mirrored.size)[state.placed].max(axis=0), state.extents)
        env.set_state(mirrored)
        rows, cpos = candidate_placements(
            pos, state.size, state.placed, inst.o_size, inst.o_item, inst.cls, support=True, flat=dim == 2
        )
        np.testing.assert_array_equal(mirrored.cand_row, rows)
        np.testing.assert_array_equal(mirrored.cand_pos, cpos)
        obs = env.observe()
        assert obs["action_mask"].sum() == len(rows)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.sampled_from([2, 3]), seed=st.integers(0, 10_000), moves=st.lists(st.integers(0, 10_000), min_size=1, max_size=6)
)
def test_carried_visits_go_to_the_mirror_image_of_each_move(dim, seed, moves):
    env, state = played_state(dim, seed, moves)
    for axes in MIRRORS[dim]:
        mirrored = mirror_state(env, state, axes)
        for j in range(len(state.cand_row)):
            one_hot = np.zeros(len(state.cand_row))
            one_hot[j] = 1.0
            pi = _carry_policy(state, mirrored, one_hot, axes)
            assert pi.sum() in (0.0, 1.0)
            if pi.sum() == 0:
                continue
            env.set_state(state)
            env.step(j)
            after = env.get_state()
            env.set_state(mirrored)
            env.step(int(pi.argmax()))
            mirrored_after = env.get_state()
            # the move's image leaves the image of the packing after the move (inside the same extents)
            np.testing.assert_array_equal(mirrored_after.placed, after.placed)
            np.testing.assert_array_equal(mirrored_after.size, after.size)
            np.testing.assert_array_equal(mirrored_after.pos[after.placed], by_hand(after, axes)[after.placed])


def test_mirrored_moves_skip_the_empty_start_and_carry_only_where_most_visits_carry():
    env, _ = played_state(3, 3, [])
    start = env.get_state()
    moves, pis = [], []
    for _ in range(8):
        m = len(env.get_state().cand_row)
        moves.append(0)
        pis.append(np.full(m, 1.0 / m, np.float32))
        env.step(0)
    mirrors, carried = mirrored_moves(env, start, moves, pis, item_key="item_features")
    assert 0 <= carried <= 1
    n = len(mirrors["states"])
    assert n == 3 * 7 and all(len(mirrors[k]) == n for k in ("actions", "masks", "pis", "items"))
    for state, f, mk, p in zip(mirrors["states"], mirrors["actions"], mirrors["masks"], mirrors["pis"]):
        env.set_state(state)
        assert f.shape[0] == mk.shape[0] == len(state.cand_row) and mk.all()
        np.testing.assert_array_equal(env.observe()["actions"][: len(mk)], f)
        assert p is None or (p.shape == mk.shape and p.sum() == pytest.approx(1.0, abs=1e-6))


def test_mirror_augment_adds_mirrored_samples_with_the_games_z():
    plain, mirrored = tiny(3, gradient_steps=0), tiny(3, gradient_steps=0, mirror_augment=True)
    plain.learn(4 * 5)
    mirrored.learn(4 * 5)
    # per game of 5 moves: 3 mirrors of each of the 4 states after the first move
    assert len(mirrored.replay_buffer) == 20 + 4 * 12 and len(plain.replay_buffer) == 20
    # the same games (mirroring draws nothing): the same z per game, more samples per game
    assert [g[3] for g in plain.replay_buffer.games] == [g[3] for g in mirrored.replay_buffer.games]
    for sample in mirrored.replay_buffer.flat():
        assert sample[2].shape == sample[1].shape and sample[2].sum() == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("mix", [0.25, 1.0])
def test_expert_selfplay_leaf_values_mix_the_rollout(mix):
    class Evaluator(BaseCallback):
        def _on_step(self) -> bool:
            self.evaluate = self.model._search.evaluate  # the self-play search's leaf evaluator
            return True

    model = tiny(3, selfplay_rollout_mix=mix, gradient_steps=0)
    seen = Evaluator()
    model.learn(4 * 5, callback=seen)
    sim = model._sim
    sim.reset(seed=5)
    sim.step(0)
    leaf = sim.get_state()
    obs = [sim.observe()]
    masks = obs[0]["action_mask"][None]
    _, v = model._network_evaluator()(obs, [leaf], np.zeros(1), masks)
    # the search self-play used is the mixed one: its values are (1 - mix) v + mix * ranked(ep completion)
    priors, mixed = seen.evaluate(obs, [leaf], np.zeros(1), masks)
    fresh_rollout = make_rollout("ep", 3)
    z = model._terminal_value(fresh_rollout([leaf], np.zeros(1)))
    np.testing.assert_allclose(mixed, (1 - mix) * v + mix * z)
    assert priors.shape == masks.shape


def test_expert_selfplay_without_a_rollout_is_one_line():
    env = gym.make("sb3_r2:BinPack3D-v0", n_items=5, side=10)
    model = R2Zero("SetPolicy", env, selfplay_rollout_mix=0.5, **TINY)
    with pytest.raises(ValueError, match="selfplay_rollout_mix > 0 needs a roll-out"):
        model.learn(4 * 5)


def test_without_expert_selfplay_the_selfplay_search_is_the_network_itself():
    class Evaluator(BaseCallback):
        def _on_step(self) -> bool:
            self.evaluate = self.model._search.evaluate
            return True

    model, seen = tiny(3, gradient_steps=0), Evaluator()
    model.learn(4 * 5, callback=seen)
    # the network's evaluator, not one mixing roll-outs in with a weight of 0
    assert seen.evaluate.__qualname__ == network_evaluator(model.policy).__qualname__


def test_selfplay_incumbent_buffer_holds_the_best_found_and_ranks_the_played_game():
    rec = Infos()
    model = tiny(3, selfplay_rollout_mix=0.5, selfplay_incumbent=True, gradient_steps=0)
    model.learn(4 * 5 * 2, callback=rec)
    played = np.array([i["episode"]["r"] for i in rec.infos])
    buffer = model.reward_buffer.values
    assert len(buffer) == len(played) == 8
    assert np.all(buffer >= played - 1e-12) and np.any(buffer > played + 1e-9)
    for info in rec.infos:  # the played return ranked against the threshold of the experts' results
        r, thr, z = info["episode"]["r"], info["rank_threshold"], info["ranked_reward"]
        assert z == (1.0 if r >= 1.0 or r > thr else -1.0) or r == thr


def test_self_competition_ranks_against_the_instances_own_greedy_play():
    items = [np.array([[2, 3, 4], [1, 2, 2], [3, 3, 1], [2, 2, 2], [1, 1, 3]]) + k % 2 for k in range(4)]
    env = gym.make("sb3_r2:BinPack3D-v0", instances=items)
    model = R2Zero("SetPolicy", env, **{**TINY, "gradient_steps": 0, "self_competition": True})
    rec = Infos()
    model.learn(4 * 5, callback=rec)
    greedy_env = BinPackEnv(dim=3, instances=items)
    ids = list(greedy_env._instances.ids)
    assert sorted(ids.index(i["instance_id"]) for i in rec.infos) == [0, 1, 2, 3]
    for info in rec.infos:  # in the order the games ended
        greedy_env.reset(options={"instance": ids.index(info["instance_id"])})
        ref = greedy_return(model.policy, greedy_env, greedy_env.get_state())
        assert info["rank_threshold"] == ref
        r = info["episode"]["r"]
        if r != ref and r < 1.0:
            assert info["ranked_reward"] == (1.0 if r > ref else -1.0)
    assert len(model.reward_buffer) == 4  # the buffer still records the played returns


def test_self_competition_needs_a_percentile():
    with pytest.raises(ValueError, match="self_competition .* needs a percentile"):
        R2Zero("SetPolicy", None, _init_setup_model=False, percentile=None, self_competition=True)


def test_levers_refuse_an_env_without_bin_packing_states():
    model = R2Zero("SetPolicy", gym.make("sb3_r2:TSP-v0", n_cities=5), **{**TINY, "mirror_augment": True})
    with pytest.raises(ValueError, match="need a bin-packing env"):
        model.learn(20)


@pytest.mark.parametrize(
    "levers",
    [
        {"selfplay_rollout_mix": 0.5, "selfplay_incumbent": True},
        {"mirror_augment": True, "self_competition": True, "chunk_games": 7},
        {"reanalyse_fraction": 0.25, "reanalyse_simulations": 3},
    ],
)
def test_lever_settings_are_saved_and_loaded(tmp_path, levers):
    model = tiny(3, **levers)
    model.learn(20)
    model.save(tmp_path / "m.zip")
    loaded = R2Zero.load(tmp_path / "m.zip", env=gym.make("sb3_r2:BinPack3D-v0", n_items=5, side=10), device="cpu")
    for name, value in levers.items():
        assert getattr(loaded, name) == value


def test_defaults_leave_the_levers_off():
    model = tiny(3)
    assert (model.selfplay_rollout_mix, model.selfplay_incumbent, model.mirror_augment, model.self_competition) == (
        0.0,
        False,
        False,
        False,
    )
    assert model.chunk_games == 25


def test_reanalysed_targets_come_from_the_current_network():
    model = tiny(3, reanalyse_fraction=0.5, gradient_steps=0)
    model.learn(4 * 5)
    samples = model.replay_buffer.flat()
    states = model._flat_states(len(samples))
    assert len(states) == len(samples) == 20 and all(s is not None for s in states)
    # each stored state is the one its sample was recorded from
    env = model._lever_env(model._sim)
    for (feats, mask, *_), state in zip(samples, states):
        env.set_state(state)
        np.testing.assert_array_equal(env.observe()["actions"][: len(mask)], feats)
    picked = [states[k] for k in (0, 7, 13)]
    masks = [samples[k][1] for k in (0, 7, 13)]
    before = model._reanalyse(picked, masks)
    with th.no_grad():  # another network: other targets, equal to a fresh search's with that network
        for p in model.policy.parameters():
            p.add_(0.3 * th.randn_like(p))
    after = model._reanalyse(picked, masks)
    search = model._make_search(env, 3)
    search.set_roots([0, 1, 2], picked, None)
    out = search.search([0, 1, 2], model.reanalyse_simulations)
    for k in range(3):
        np.testing.assert_allclose(after[k], out.policy_target[k, : len(masks[k])].astype(np.float32))
        assert after[k].sum() == pytest.approx(1.0, abs=1e-5)
    assert any(not np.allclose(b, a) for b, a in zip(before, after))


def test_reanalyse_replaces_the_sampled_targets_in_training(monkeypatch):
    model = tiny(3, reanalyse_fraction=0.25, gradient_steps=3, batch_size=8)
    calls = []
    real = model._reanalyse

    def spy(states, masks):
        calls.append(len(states))
        return real(states, masks)

    monkeypatch.setattr(model, "_reanalyse", spy)
    model.learn(4 * 5)
    assert calls == [2, 2, 2]  # round(0.25 * 8) samples of each of the 3 steps


def test_reanalyse_leaves_loaded_games_alone(tmp_path):
    model = tiny(3, reanalyse_fraction=1.0, gradient_steps=0)
    model.learn(4 * 5)
    model.save_replay_buffer(tmp_path / "d.npz")
    model.load_replay_buffer(tmp_path / "d.npz")
    assert model._flat_states(len(model.replay_buffer)) == [None] * 20


LEVERS = ("chunk_games", "selfplay_rollout_mix", "selfplay_incumbent", "mirror_augment", "self_competition")


def test_model_files_from_before_the_levers_load_with_them_off(tmp_path):
    model = tiny(3)
    # as a file written before these settings existed
    model.save(tmp_path / "old.zip", exclude=[*LEVERS, "reanalyse_fraction", "reanalyse_simulations"])
    loaded = R2Zero.load(tmp_path / "old.zip", device="cpu")
    assert [getattr(loaded, name) for name in LEVERS] == [25, 0.0, False, False, False]
    assert (loaded.reanalyse_fraction, loaded.reanalyse_simulations) == (0.0, 8)

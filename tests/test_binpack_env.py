"""The bin-packing environments: MDP, feasibility invariants, reachability of the optimum, API contracts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sb3_r2  # noqa: F401
from sb3_r2.baselines.known_packing import replay_packing
from sb3_r2.envs import BinPackEnv, check_packing, generate, packing_reward


def play_random(env: BinPackEnv, rng: np.random.Generator, **reset_kwargs) -> tuple[float, dict, int]:
    obs, info = env.reset(**reset_kwargs)
    done, steps, reward = False, 0, 0.0
    while not done:
        mask = obs["action_mask"]
        assert mask.any(), "a non-terminal state without a legal action"
        assert mask[: mask.sum()].all(), "legal actions must be the first slots"
        obs, reward, done, trunc, info = env.step(int(rng.choice(np.flatnonzero(mask))))
        assert not trunc
        assert isinstance(reward, float)
        assert isinstance(done, bool)
        if not done:
            assert reward == 0.0
        steps += 1
    return reward, info, steps


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.sampled_from([2, 3]),
    n_items=st.integers(1, 20),
    side=st.integers(4, 12),
    seed=st.integers(0, 2**31),
    support=st.booleans(),
)
def test_random_play_is_always_feasible(dim, n_items, side, seed, support):
    n_items = min(n_items, side**dim)
    env = BinPackEnv(dim=dim, n_items=n_items, side=side, support=support)
    reward, info, steps = play_random(env, np.random.default_rng(seed), seed=seed)
    assert steps == n_items
    items = env.items
    pos, size = env.packing()
    assert check_packing(items, pos, size, support=support) == []
    assert 0.0 < reward <= 1.0
    assert reward == pytest.approx(packing_reward(items, pos, size), abs=1e-12)
    assert info["reward"] == reward
    assert info["is_success"] == (reward == 1.0)
    assert sorted(p["item"] for p in info["placements"]) == list(range(n_items))
    assert info["cost"] == pytest.approx(info["ideal_cost"] / reward)


@settings(max_examples=25, deadline=None)
@given(
    items=st.lists(st.tuples(st.integers(1, 6), st.integers(1, 6), st.integers(1, 6)), min_size=1, max_size=12),
    seed=st.integers(0, 1000),
)
def test_arbitrary_item_lists_are_packed_feasibly(items, seed):
    env = BinPackEnv(dim=3, n_items=12)
    reward, _, steps = play_random(env, np.random.default_rng(seed), options={"items": items})
    assert steps == len(items)
    pos, size = env.packing()
    assert check_packing(np.array(items), pos, size) == []
    assert reward == pytest.approx(packing_reward(np.array(items), pos, size))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("n_items", [10, 30])
def test_generator_optimum_is_reachable(dim, n_items):
    env = BinPackEnv(dim=dim, n_items=n_items)
    for seed in range(100):
        items, positions, sizes = generate(dim, n_items, 10, seed, return_solution=True)
        assert check_packing(items, positions, sizes) == []
        reward, info = replay_packing(env, items, positions, sizes)
        assert reward == 1.0
        assert info["is_success"]


@pytest.mark.parametrize("dim", [2, 3])
def test_reset_seed_is_deterministic(dim):
    a, b = BinPackEnv(dim=dim), BinPackEnv(dim=dim)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    for k in oa:
        np.testing.assert_array_equal(oa[k], ob[k])
    np.testing.assert_array_equal(a.items, b.items)
    oc, _ = b.reset(seed=8)
    assert not np.array_equal(a.items, b.items) or not np.array_equal(oa["actions"], oc["actions"])
    # the second episode after a seeded reset is deterministic too
    a.reset()
    b.reset(seed=7)
    b.reset()
    np.testing.assert_array_equal(a.items, b.items)


@pytest.mark.parametrize("env_id", ["BinPack2D-v0", "BinPack3D-v0", "sb3_r2:BinPack2D-v0"])
def test_registered_and_checkers_pass(env_id):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(env_id, n_items=6)
    gym_check(env.unwrapped, skip_render_check=True)
    sb3_check(env.unwrapped)
    assert env.unwrapped.action_masks().dtype == bool


def test_make_with_prefix_works_in_a_fresh_interpreter():
    import subprocess
    import sys

    code = "import gymnasium as gym; e = gym.make('sb3_r2:BinPack3D-v0'); print(e.reset(seed=0)[0]['actions'].shape)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(272, 13)"


@pytest.mark.parametrize("dim", [2, 3])
def test_illegal_actions_raise_and_leave_state_unchanged(dim):
    env = BinPackEnv(dim=dim, n_items=5)
    obs, _ = env.reset(seed=0)
    state = env.get_state()
    n_legal = int(obs["action_mask"].sum())
    for bad in (n_legal, env.max_candidates, -1, 1.5, "a", None):
        with pytest.raises(ValueError):
            env.step(bad)
        assert env.get_state() is state
    env.step(np.int64(0))
    with pytest.raises(RuntimeError):
        BinPackEnv(dim=dim).step(0)


@pytest.mark.parametrize("dim", [2, 3])
def test_get_set_state_round_trip(dim):
    env = BinPackEnv(dim=dim, n_items=8)
    env.reset(seed=3)
    env.step(0)
    s = env.get_state()
    obs = env.observe()
    _, r1, _, _, _ = env.step(1)
    after = env.observe()
    env.set_state(s)
    for k in obs:
        np.testing.assert_array_equal(env.observe()[k], obs[k])
    env.step(1)
    for k in after:
        np.testing.assert_array_equal(env.observe()[k], after[k])
    with pytest.raises(TypeError):
        env.set_state((1, 2))


def test_equal_items_are_one_choice_and_rotations_deduplicated():
    env = BinPackEnv(dim=3, n_items=3)
    env.reset(options={"items": [[2, 2, 2], [2, 2, 2], [1, 2, 3]]})
    cands = env.candidates()
    # cube: 1 orientation, only item 0 of the two equal cubes; (1,2,3): 6 orientations; all at the origin
    assert sorted(c["item"] for c in cands) == [0] + [2] * 6
    assert len({tuple(c["size"]) for c in cands if c["item"] == 2}) == 6


def test_support_rule_and_floor():
    env = BinPackEnv(dim=2, n_items=2)
    env.reset(options={"items": [[2, 1], [4, 1]]})
    first = next(a for a, c in enumerate(env.candidates()) if c["size"] == [2, 1])
    env.step(first)  # 2x1 at the origin
    cands = env.candidates()
    # the 4-wide bar cannot rest on the 2-wide one with its centre (x=2) ... it can: centre x=2 is the edge
    on_top = [c for c in cands if c["position"][1] == 1]
    assert all(c["position"][0] * 2 + c["size"][0] <= 4 for c in on_top)
    assert any(c["position"] == [2, 0] for c in cands)


def test_pruning_keeps_cheapest():
    env = BinPackEnv(dim=3, n_items=10, max_candidates=5)
    env.reset(seed=0)
    s = env.get_state()
    assert len(s.cand_row) == 5 < s.n_raw_candidates
    full = BinPackEnv(dim=3, n_items=10)
    full.reset(seed=0)
    fs = full.get_state()
    costs = np.sort(full._cost(fs.cand_ext))
    np.testing.assert_allclose(np.sort(env._cost(s.cand_ext)), costs[:5])


def test_instances_are_cycled(tmp_path):
    from sb3_r2.envs import InstanceSet, save_instances

    inst = InstanceSet(2, [generate(2, 4, 10, k) for k in range(3)] + [generate(2, 6, 10, 9)])
    path = tmp_path / "i.json"
    save_instances(path, inst)
    env = BinPackEnv(dim=2, instances=str(path))
    assert env.n_items == 6
    seen = []
    for _ in range(5):
        _, info = env.reset()
        seen.append(info["instance_id"])
    assert seen == ["i0", "i1", "i2", "i3", "i0"]
    _, info = env.reset(options={"instance": 2})
    np.testing.assert_array_equal(env.items, inst.items[2])
    reward, info, steps = play_random(env, np.random.default_rng(0), options={"instance": 2})
    assert steps == 4  # shorter instances pad the observation, not the episode
    with pytest.raises(ValueError, match="3D"):
        BinPackEnv(dim=3, instances=inst)


@pytest.mark.parametrize(
    "bad", [dict(dim=4), dict(n_items=0), dict(n_items=2000), dict(max_candidates=0), dict(render_mode="x")]
)
def test_bad_arguments(bad):
    kwargs = dict(dim=3, n_items=10)
    kwargs.update(bad)
    with pytest.raises(ValueError):
        BinPackEnv(**kwargs)


@pytest.mark.parametrize("dim", [2, 3])
def test_render_modes(dim):
    env = BinPackEnv(dim=dim, n_items=6, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape[2] == 3
    for _ in range(6):
        env.step(0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and (img != 255).any()
    env = BinPackEnv(dim=dim, n_items=6, render_mode="ansi")
    env.reset(seed=0)
    for _ in range(6):
        env.step(0)
    text = env.render()
    assert "bin" in text and "A" in text


def test_sample_draws_legal_actions():
    env = BinPackEnv(dim=3, n_items=10)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(10):
        a = env.action_space.sample()
        assert env.action_masks()[a]
        env.step(a)


def test_maskable_ppo_multi_input_policy_runs_unchanged():
    from sb3_contrib import MaskablePPO

    env = gym.make("BinPack2D-v0", n_items=5)
    model = MaskablePPO("MultiInputPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0)
    model.learn(64)
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
    assert env.unwrapped.action_masks()[int(action)]


@pytest.mark.parametrize("dim", [2, 3])
def test_observation_features_match_their_definition(dim):
    """The compiled feature kernel against a plain numpy reading of the README's feature list."""
    from sb3_r2.envs.geometry import bin_cost, ideal_cost

    env = BinPackEnv(dim=dim, n_items=9)
    obs, _ = env.reset(seed=11)
    for step in range(4):
        s = env.get_state()
        inst, n, m = s.inst, 9, len(s.cand_row)
        scale = inst.total_volume ** (1 / dim)
        ax = [0, 2] if dim == 2 else [0, 1, 2]
        it = obs["item_features"]
        np.testing.assert_allclose(it[:, :dim], -np.sort(-inst.items, axis=1) / scale, rtol=1e-6)
        np.testing.assert_array_equal(it[:, dim], 1.0)
        np.testing.assert_array_equal(it[:, dim + 1], s.placed)
        np.testing.assert_allclose(it[:, dim + 2 : 2 * dim + 2], s.pos[:, ax] / scale, rtol=1e-6)
        np.testing.assert_allclose(it[:, 2 * dim + 2 :], s.size[:, ax] / scale, rtol=1e-6)
        a = obs["actions"]
        cands = env.candidates()
        ext = s.cand_ext[:, ax].astype(float)
        vol = np.array([np.prod(c["size"]) for c in cands], float)
        after = s.placed_volume + vol
        np.testing.assert_allclose(a[:m, :dim], [np.array(c["size"]) / scale for c in cands], rtol=1e-6)
        np.testing.assert_allclose(a[:m, dim : 2 * dim], [np.array(c["position"]) / scale for c in cands], rtol=1e-6)
        np.testing.assert_allclose(a[:m, 2 * dim : 3 * dim], ext / scale, rtol=1e-6)
        np.testing.assert_allclose(a[:m, 3 * dim], [ideal_cost(v, dim) for v in after] / bin_cost(ext), rtol=1e-5)
        np.testing.assert_allclose(a[:m, 3 * dim + 1], after / np.prod(ext, axis=1), rtol=1e-6)
        np.testing.assert_allclose(a[:m, 3 * dim + 2], (step + 1) / n, rtol=1e-6)
        np.testing.assert_allclose(a[:m, 3 * dim + 3], vol / inst.total_volume, rtol=1e-6)
        np.testing.assert_array_equal(a[m:], 0.0)
        obs, *_ = env.step(step % m)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.sampled_from([2, 3]),
    n_items=st.integers(1, 14),
    depth=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**16),
    support=st.booleans(),
    max_candidates=st.sampled_from([None, 1, 3]),
)
def test_random_playout_equals_stepping_random_moves(dim, n_items, depth, seed, support, max_candidates):
    # plain MCTS roll-outs take this fast path; it must be the stepped roll-out, draw for draw
    env = BinPackEnv(dim=dim, n_items=n_items, support=support, max_candidates=max_candidates)
    rng = np.random.default_rng(seed)
    env.reset(options={"items": generate(dim, n_items, 4, rng)})
    for _ in range(int(depth * n_items)):
        env.step(int(rng.integers(len(env.get_state().cand_row))))
    start = env.get_state()
    fast = env.random_playout(start, np.random.default_rng(seed + 1))
    assert env.get_state() is start and isinstance(fast, float)
    stepped, done, draws = 0.0, start.t == n_items, np.random.default_rng(seed + 1)
    while not done:
        legal = np.flatnonzero(env.action_masks())
        _, r, done, _, _ = env.step(int(legal[draws.integers(len(legal))]))
        stepped += r
    assert fast == stepped


def _tight(axis, box_lo, box_hi, lo, hi):
    """At 0 along ``axis``, or touching the far face of a placed box that overlaps along the two other axes."""
    others = [o for o in range(3) if o != axis]
    return box_lo[axis] == 0 or any(
        hi[k, axis] == box_lo[axis] and all(box_lo[o] < hi[k, o] and lo[k, o] < box_hi[o] for o in others)
        for k in range(len(lo))
    )


def reference_candidates(pos, size, placed, o_size, o_item, cls, support, strict, flat):
    """The candidate rule of ``envs/geometry.py``'s docstring, written out directly (slow, no shared code)."""
    done = np.flatnonzero(placed)
    lo, hi = pos[done], pos[done] + size[done]
    xs = sorted({0, *hi[:, 0].tolist()})
    ys = [0] if flat else sorted({0, *hi[:, 1].tolist()})
    reps = {min(i for i in range(len(cls)) if not placed[i] and cls[i] == c) for c in set(cls[~placed].tolist())}
    out = []
    for r, (a, b, c) in enumerate(o_size.tolist()):
        if o_item[r] not in reps:
            continue
        for x in xs:
            for y in ys:
                over = [k for k in range(len(done)) if x < hi[k, 0] and lo[k, 0] < x + a and y < hi[k, 1] and lo[k, 1] < y + b]
                z = max([hi[k, 2] for k in over], default=0)
                if support and z > 0 and not any(
                    hi[k, 2] == z and 2 * lo[k, 0] <= 2 * x + a <= 2 * hi[k, 0] and 2 * lo[k, 1] <= 2 * y + b <= 2 * hi[k, 1]
                    for k in range(len(done))
                ):
                    continue
                box = ((x, y, z), (x + a, y + b, z + c))
                if strict and not (_tight(0, *box, lo, hi) and _tight(1, *box, lo, hi)):
                    continue
                out.append((r, x, y, z))
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.sampled_from([2, 3]),
    n_items=st.integers(1, 16),
    side=st.integers(3, 8),
    depth=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**16),
    support=st.booleans(),
    strict=st.booleans(),
)
def test_candidate_kernel_follows_the_documented_rule(dim, n_items, side, depth, seed, support, strict):
    from sb3_r2.envs.geometry import _candidates_kernel

    n_items = min(n_items, side**dim)
    env = BinPackEnv(dim=dim, n_items=n_items, support=support)
    rng = np.random.default_rng(seed)
    env.reset(options={"items": generate(dim, n_items, side, rng)})
    for _ in range(int(depth * (n_items - 1))):
        env.step(int(rng.integers(len(env.get_state().cand_row))))
    s = env.get_state()
    i = s.inst
    args = (s.pos, s.size, s.placed, i.o_size, i.o_item, i.cls, support, strict, dim == 2)
    rows, cpos = _candidates_kernel(*args)
    assert [(int(r), *map(int, p)) for r, p in zip(rows, cpos)] == reference_candidates(*args)

"""The set network of sec. 4.2 (sb3_r2/r2zero/policies.py): equivariance, masking, padding, MaskablePPO."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch as th
from gymnasium import spaces

from sb3_r2.r2zero.policies import MaskableSetPolicy, SetNetwork, SetPolicy

th.set_num_threads(1)


def constant_lr(_progress: float) -> float:
    return 1e-3


def random_batch(b: int, k: int, f: int, seed: int) -> tuple[th.Tensor, th.Tensor]:
    g = th.Generator().manual_seed(seed)
    actions = th.rand(b, k, f, generator=g)
    mask = th.rand(b, k, generator=g) < 0.6
    mask[:, 0] = True
    return actions, mask


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("k", [5, 17])
def test_permutation_equivariance(seed, k):
    th.manual_seed(seed)
    net = SetNetwork(10, embed_dim=32, head_dim=32)
    actions, mask = random_batch(4, k, 10, seed)
    perm = th.randperm(k, generator=th.Generator().manual_seed(seed + 100))
    logits, value = net(actions, mask)
    logits_p, value_p = net(actions[:, perm], mask[:, perm])
    th.testing.assert_close(logits_p, logits[:, perm], rtol=1e-5, atol=1e-5)
    th.testing.assert_close(value_p, value, rtol=1e-5, atol=1e-5)


def test_masked_logits_are_finite_min_and_padding_is_trimmed():
    net = SetNetwork(7, embed_dim=16, head_dim=16)
    actions, mask = random_batch(3, 6, 7, 0)
    logits, value = net(actions, mask)
    assert th.isfinite(logits).all() and th.isfinite(value).all()
    assert (logits[~mask] == th.finfo(logits.dtype).min).all()
    assert (value.abs() <= 1).all()
    # extra invalid padding slots and garbage in invalid slots change nothing
    pad = th.cat([actions, th.randn(3, 9, 7) * 100], dim=1)
    pad[:, :6][~mask] = 1e4
    logits2, value2 = net(pad, th.cat([mask, th.zeros(3, 9, dtype=th.bool)], dim=1))
    th.testing.assert_close(logits2[:, :6], logits)
    th.testing.assert_close(value2, value)


@pytest.mark.parametrize("n_valid", [0, 1, 3])
def test_any_number_of_valid_candidates(n_valid):
    net = SetNetwork(4, embed_dim=8, head_dim=8)
    actions = th.rand(2, 5, 4)
    mask = th.zeros(2, 5, dtype=th.bool)
    mask[0, :n_valid] = True
    logits, value = net(actions, mask)
    assert logits.shape == (2, 5) and value.shape == (2,)
    assert th.isfinite(value).all()
    if n_valid:
        p = th.softmax(logits[0].detach(), -1)
        assert p[n_valid:].sum() == 0 and float(p[:n_valid].sum()) == pytest.approx(1.0)


def test_set_policy_predict_and_evaluate_numpy():
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=5)
    policy = SetPolicy(env.observation_space, env.action_space, constant_lr, embed_dim=16, head_dim=16)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)
    assert obs["action_mask"][int(action)]
    priors, values = policy.evaluate_numpy(obs["actions"][None], obs["action_mask"][None])
    assert priors.shape == (1, env.action_space.n) and values.shape == (1,)
    assert priors[0][~obs["action_mask"]].sum() == 0 and priors.sum() == pytest.approx(1.0)


@pytest.mark.parametrize(
    "space",
    [spaces.Box(0, 1, (4,)), spaces.Dict({"actions": spaces.Box(0, 1, (3, 2))})],
)
def test_bad_observation_space_is_rejected(space):
    with pytest.raises(ValueError, match="'actions'"):
        SetPolicy(space, spaces.Discrete(3), constant_lr)


def test_maskable_ppo_trains_with_the_set_policy(tmp_path):
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.monitor import Monitor

    from sb3_r2.common.ranked_reward import RankedRewardWrapper

    env = RankedRewardWrapper(Monitor(gym.make("sb3_r2:BinPack2D-v0", n_items=4)), max_reward=1.0, seed=0)
    model = MaskablePPO(
        MaskableSetPolicy,
        env,
        n_steps=64,
        batch_size=32,
        n_epochs=2,
        seed=0,
        policy_kwargs={"embed_dim": 16, "head_dim": 16},
    )
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(256)
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, action_masks=env.action_masks(), deterministic=True)
    assert env.action_masks()[int(action)]
    model.save(tmp_path / "ppo.zip")
    loaded = MaskablePPO.load(tmp_path / "ppo.zip")
    a2, _ = loaded.predict(obs, action_masks=env.action_masks(), deterministic=True)
    assert int(a2) == int(action)

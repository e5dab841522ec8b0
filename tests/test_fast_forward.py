"""The numpy forward of the set network (sb3_r2/r2zero/fast_forward.py) against torch, and its use by evaluate_numpy."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torch import nn

from sb3_r2.r2zero import R2Zero, fast_forward
from sb3_r2.r2zero.fast_forward import NumpySetForward, numpy_activation
from sb3_r2.r2zero.policies import SetNetwork, SetPolicy

th.set_num_threads(1)

NUMPY_ACTIVATIONS = [nn.ReLU, nn.Tanh, nn.LeakyReLU, nn.Sigmoid, nn.Identity]
TORCH_ONLY_ACTIVATIONS = [nn.ELU, nn.GELU, nn.Softplus]


def constant_lr(_progress: float) -> float:
    return 1e-3


def torch_reference(net: SetNetwork, actions: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """evaluate_numpy's torch computation: trimmed forward, softmax, padded priors."""
    k = masks.shape[1]
    slots = np.flatnonzero(masks.any(axis=0))
    m = int(slots[-1]) + 1 if len(slots) else 1
    with th.no_grad():
        logits, value = net(th.as_tensor(actions[:, :m]), th.as_tensor(masks[:, :m]))
    out = np.zeros((len(masks), k))
    out[:, :m] = th.softmax(logits, dim=-1).double().numpy()
    return out, value.double().numpy()


def assert_same(got: tuple[np.ndarray, np.ndarray], want: tuple[np.ndarray, np.ndarray]) -> None:
    assert got[0].dtype == np.float64 and got[1].dtype == np.float64
    assert got[0].shape == want[0].shape and got[1].shape == want[1].shape
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-5, atol=1e-6)


@st.composite
def batches(draw):
    b, k, f = draw(st.integers(1, 6)), draw(st.integers(1, 12)), draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    actions = (rng.normal(size=(b, k, f)) * draw(st.sampled_from([0.1, 1.0, 10.0]))).astype(np.float32)
    masks = rng.random((b, k)) < draw(st.sampled_from([0.0, 0.3, 0.7, 1.0]))
    if draw(st.booleans()) and k > 1:  # trailing invalid slots in every row
        masks[:, draw(st.integers(1, k - 1)) :] = False
    if draw(st.booleans()):  # an all-invalid row
        masks[draw(st.integers(0, b - 1))] = False
    return actions, masks


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    data=batches(),
    embed=st.integers(1, 16),
    head=st.integers(1, 16),
    n_layers=st.integers(1, 3),
    act=st.sampled_from(NUMPY_ACTIVATIONS),
    squash=st.booleans(),
    seed=st.integers(0, 1000),
)
def test_numpy_forward_equals_torch(data, embed, head, n_layers, act, squash, seed):
    actions, masks = data
    th.manual_seed(seed)
    kwargs = {"embed_dim": embed, "n_layers": n_layers, "head_dim": head, "activation_fn": act, "squash_value": squash}
    net = SetNetwork(actions.shape[2], **kwargs)
    got = NumpySetForward(net)(actions, masks)
    want = torch_reference(net, actions, masks)
    assert_same(got, want)
    p = got[0]
    # the contract: rows sum to 1 over the valid slots (an all-invalid row: uniform over the trimmed slots,
    # as torch's softmax of equal logits), 0 beyond the batch's last valid slot
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-6)
    rows = masks.any(axis=1)
    assert (p[rows][~masks[rows]] == 0).all()
    slots = np.flatnonzero(masks.any(axis=0))
    assert (p[:, (slots[-1] + 1 if len(slots) else 1) :] == 0).all()


def test_numpy_activations_are_the_modules():
    x = th.linspace(-100, 100, 2001)
    for module in [nn.ReLU(), nn.Tanh(), nn.Sigmoid(), nn.Identity(), nn.LeakyReLU(), nn.LeakyReLU(0.3)]:
        a = x.numpy().copy()
        numpy_activation(module)(a)
        np.testing.assert_allclose(a, module(x).numpy(), rtol=1e-6, atol=1e-7)
    for cls in TORCH_ONLY_ACTIVATIONS:
        assert numpy_activation(cls()) is None

    class MyReLU(nn.ReLU):  # a subclass may compute something else
        pass

    assert numpy_activation(MyReLU()) is None
    assert not NumpySetForward.supports(SetNetwork(3, embed_dim=4, head_dim=4, activation_fn=MyReLU))


def make_policy(k: int = 9, f: int = 5, **kwargs) -> SetPolicy:
    obs = spaces.Dict(
        {"actions": spaces.Box(-np.inf, np.inf, (k, f), np.float32), "action_mask": spaces.MultiBinary(k)},
    )
    return SetPolicy(obs, spaces.Discrete(k), constant_lr, embed_dim=8, head_dim=8, **kwargs)


def random_obs(b: int, k: int = 9, f: int = 5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    masks = rng.random((b, k)) < 0.6
    masks[:, 0] = True
    masks[:, -2:] = False
    return rng.normal(size=(b, k, f)).astype(np.float32), masks


def test_evaluate_numpy_uses_the_numpy_forward_below_the_crossover(monkeypatch):
    policy = make_policy()
    actions, masks = random_obs(4)
    calls = []
    real = NumpySetForward.__call__
    monkeypatch.setattr(NumpySetForward, "__call__", lambda self, *a: calls.append(1) or real(self, *a))
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(policy.net, actions, masks))
    assert calls == [1]
    policy.numpy_forward_max_rows = 4 * 9 - 1  # B * K above it: torch
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(policy.net, actions, masks))
    assert calls == [1]


@pytest.mark.parametrize("act", TORCH_ONLY_ACTIVATIONS)
def test_evaluate_numpy_falls_back_to_torch_for_other_activations(act):
    policy = make_policy(activation_fn=act)
    actions, masks = random_obs(3)
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(policy.net, actions, masks))
    assert policy._numpy_forward is not None and policy._numpy_forward[2] is None


def test_numpy_forward_gives_way_when_the_parameters_leave_float32():
    policy = make_policy()
    actions, masks = random_obs(3)
    policy.evaluate_numpy(actions, masks)
    fast = policy._numpy_forward[2]
    policy.to(th.float64)  # (the torch SetNetwork itself only runs in float32: it casts the input)
    assert fast(actions, masks) is None
    with pytest.raises(RuntimeError, match="dtype"):  # torch's error, not stale float32 weights
        policy.evaluate_numpy(actions, masks)
    policy.to(th.float32)  # back: the numpy forward again, on the new storage
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(policy.net, actions, masks))
    assert policy._numpy_forward[2] is fast


def train_step(policy: SetPolicy, actions: np.ndarray, masks: np.ndarray) -> None:
    logits, value = policy.net(th.as_tensor(actions), th.as_tensor(masks))
    loss = -th.log_softmax(logits, -1)[:, 0].mean() + (value - 1).pow(2).mean()
    policy.optimizer.zero_grad()
    loss.backward()
    policy.optimizer.step()


@pytest.mark.parametrize("foreach", [False, True])
def test_evaluate_numpy_sees_optimizer_steps(foreach):
    policy = make_policy(optimizer_kwargs={"foreach": foreach})
    actions, masks = random_obs(5)
    before = policy.evaluate_numpy(actions, masks)
    for _ in range(3):
        train_step(policy, actions, masks)
        now = policy.evaluate_numpy(actions, masks)
        assert_same(now, torch_reference(policy.net, actions, masks))
    assert not np.allclose(now[1], before[1])


def test_evaluate_numpy_sees_load_state_dict_and_replaced_parameters():
    policy, other = make_policy(), make_policy()
    actions, masks = random_obs(5)
    policy.evaluate_numpy(actions, masks)
    policy.load_state_dict(other.state_dict())  # copies in place
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(other.net, actions, masks))
    third = make_policy()
    policy.load_state_dict(third.state_dict(), assign=True)  # new parameter objects
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(third.net, actions, masks))
    with th.no_grad():
        policy.net.pi_embed.weight.data = th.randn_like(policy.net.pi_embed.weight)  # new storage
        policy.net.value_head[0].weight.data.mul_(3.0)  # in place through .data (no version bump)
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(policy.net, actions, masks))


def test_evaluate_numpy_sees_set_parameters(tmp_path):
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=4)
    a = R2Zero("SetPolicy", env, seed=0, device="cpu", policy_kwargs={"embed_dim": 8, "head_dim": 8})
    b = R2Zero("SetPolicy", env, seed=1, device="cpu", policy_kwargs={"embed_dim": 8, "head_dim": 8})
    obs, _ = env.reset(seed=0)
    actions, masks = obs["actions"][None], obs["action_mask"][None]
    a.policy.evaluate_numpy(actions, masks)
    a.set_parameters(b.get_parameters())
    assert_same(a.policy.evaluate_numpy(actions, masks), torch_reference(b.policy.net, actions, masks))
    b.save(tmp_path / "b.zip")
    c = R2Zero.load(tmp_path / "b.zip", device="cpu")
    assert_same(c.policy.evaluate_numpy(actions, masks), torch_reference(b.policy.net, actions, masks))


@pytest.fixture(params=["numpy products", "torch products"])
def product_kernel(request, monkeypatch):
    """Both kernels of the linear layers: numpy's matmul (small products) and torch's addmm (large ones)."""
    if request.param == "torch products":
        monkeypatch.setattr(fast_forward, "_NUMPY_MATMUL_MAX", 0)
    return request.param


def test_both_product_kernels_equal_torch(product_kernel):
    policy = make_policy(n_layers=3)
    actions, masks = random_obs(6, seed=5)
    masks[2] = False
    assert_same(policy.evaluate_numpy(actions, masks), torch_reference(policy.net, actions, masks))


def test_numpy_forward_is_deterministic_and_takes_read_only_input(product_kernel):
    policy = make_policy()
    actions, masks = random_obs(7, seed=3)
    first = policy.evaluate_numpy(actions, masks)
    actions.flags.writeable = False
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # th.from_numpy warns on read-only arrays
        for _ in range(20):
            again = policy.evaluate_numpy(actions, masks)
            np.testing.assert_array_equal(again[0], first[0])
            np.testing.assert_array_equal(again[1], first[1])
    assert not actions.flags.writeable  # the input is not written


def test_numpy_forward_on_the_real_envs_at_search_batch_sizes():
    for dim in (2, 3):
        env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=10)
        policy = R2Zero("SetPolicy", env, seed=0, device="cpu").policy
        obs, _ = env.reset(seed=0)
        batch = []
        while len(batch) < 8:
            batch.append(obs)
            obs, _, term, trunc, _ = env.step(int(np.flatnonzero(obs["action_mask"])[-1]))
            if term or trunc:
                obs, _ = env.reset(seed=len(batch))
        for b in (1, 8):
            actions = np.stack([o["actions"] for o in batch[:b]])
            masks = np.stack([o["action_mask"] for o in batch[:b]])
            assert_same(policy.evaluate_numpy(actions, masks), torch_reference(policy.net, actions, masks))

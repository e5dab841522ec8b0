"""The ``supervised`` baseline (appendix B) and ``r2-cpsat`` (R2 packing as a CP-SAT hint)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_r2.baselines import SolveOptions, get_method
from sb3_r2.baselines.supervised import optimal_demonstrations, train_supervised
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import bin_cost, check_packing, packing_reward
from sb3_r2.r2zero.inference import default_model_path, greedy_packing, load_model

th.set_num_threads(1)


def _shipped(dim: int):
    # the models ship inside the package: a missing one is a packaging bug, not a reason to skip
    return default_model_path(dim, "supervised")


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 7])
def test_demonstrations_replay_to_reward_one(dim, seed):
    n_inst, n = 4, 8
    pairs = optimal_demonstrations(dim, n_inst, n_items=n, seed=seed)
    assert len(pairs) == n_inst * n
    rng = np.random.default_rng(seed)  # the same instance stream as the demonstrations
    env = BinPackEnv(dim=dim, n_items=n)
    for g in range(n_inst):
        items, _, _ = generate(dim, n, 10, rng, return_solution=True)
        obs, _ = env.reset(options={"items": items})
        for t in range(n):
            actions, target = pairs[g * n + t]
            m = int(obs["action_mask"].sum())
            assert actions.shape == (m, env.action_features) and 0 <= target < m
            np.testing.assert_array_equal(actions, obs["actions"][:m])
            obs, reward, done, _, info = env.step(target)
        assert done and reward == pytest.approx(1.0) and info["is_success"]


@pytest.mark.parametrize("dim", [2, 3])
def test_shipped_model_loads_and_beats_random(dim):
    model = load_model(str(_shipped(dim)), dim)
    assert model.observation_space["actions"].shape[1] == 3 * dim + 4
    sup, rnd = get_method("supervised"), get_method("random")
    rng = np.random.default_rng(4242)
    rewards_sup, rewards_rnd = [], []
    for k in range(10):
        items = generate(dim, 10, 10, rng)
        res = sup(items, dim, SolveOptions())
        assert check_packing(items, res.positions, res.sizes) == []
        rewards_sup.append(packing_reward(items, res.positions, res.sizes))
        r = rnd(items, dim, SolveOptions(seed=k))
        rewards_rnd.append(packing_reward(items, r.positions, r.sizes))
    assert np.mean(rewards_sup) > np.mean(rewards_rnd) + 0.05
    # predict() on the env's observation gives the same greedy moves (the R2Zero model format)
    env = BinPackEnv(dim=dim, n_items=10)
    obs, _ = env.reset(options={"items": items})
    assert int(model.predict(obs)[0]) == int(
        model.policy.net(th.as_tensor(obs["actions"][None]), th.as_tensor(obs["action_mask"][None]))[0].argmax()
    )


@pytest.mark.parametrize("dim", [2, 3])
def test_training_learns_and_saves(tmp_path, dim):
    model = train_supervised(dim, n_items=6, n_instances=60, epochs=3, batch_size=32, seed=1, validation=0.2)
    info = model.supervised_info
    assert info["pairs"] == 48 * 6 and info["val_pairs"] == 12 * 6
    assert info["log"][-1]["loss"] < info["log"][0]["loss"]
    path = tmp_path / "sup.zip"
    model.save(path)
    loaded = load_model(str(path), dim)
    res = get_method("supervised")(generate(dim, 6, 10, 3), dim, SolveOptions(model=str(path)))
    assert res.positions.shape == (6, dim)
    items = generate(dim, 6, 10, 5)
    assert greedy_packing(loaded, items, dim)[2] == pytest.approx(greedy_packing(model, items, dim)[2])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_instances": 0}, "n_instances"),
        ({"epochs": 0}, "epochs"),
        ({"batch_size": 1.5}, "batch_size"),
        ({"validation": 1.0}, "validation"),
    ],
)
def test_train_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        train_supervised(2, **{"n_instances": 10, "epochs": 1, **kwargs})


def test_supervised_model_errors(tmp_path):
    items = generate(2, 10, 10, 0)
    with pytest.raises(FileNotFoundError):
        get_method("supervised")(items, 2, SolveOptions(model=str(tmp_path / "missing.zip")))
    with pytest.raises(ValueError, match="2D"):  # a 2D model on 3D items
        get_method("supervised")(generate(3, 10, 10, 0), 3, SolveOptions(model=str(_shipped(2))))


@pytest.mark.parametrize(("dim", "n"), [(2, 10), (2, 14), (3, 10)])
def test_r2_cpsat_feasible_and_never_worse_than_r2(dim, n):
    pytest.importorskip("ortools")
    r2_model = default_model_path

    r2_model(dim)  # raises if the shipped model is missing
    items = generate(dim, n, 10, 11)
    opts = SolveOptions(time_limit=2.0, simulations=8, workers=1, seed=0)
    r2 = get_method("r2")(items, dim, opts)
    res = get_method("r2-cpsat")(items, dim, opts)
    assert check_packing(items, res.positions, res.sizes) == []
    r2_reward = packing_reward(items, r2.positions, r2.sizes)
    reward = packing_reward(items, res.positions, res.sizes)
    assert reward >= r2_reward - 1e-9
    assert res.extra["r2_cost"] == pytest.approx(float(bin_cost((r2.positions + r2.sizes).max(axis=0))))  # same r2 run
    assert res.extra["source"] in ("cpsat", "hint") and res.extra["improved"] == (reward > r2_reward + 1e-9)
    with pytest.raises(ValueError, match="time_limit"):
        get_method("r2-cpsat")(items, dim, SolveOptions(time_limit=0.0))

"""The TSP attention policy (sb3_r2.r2zero.tsp_attention): equivariance in the city order, SetPolicy's interface."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_r2.baselines.tsp.multi_start import search_tour
from sb3_r2.envs.tsp import TSPEnv, check_tour, generate_coords
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.tsp_attention import TSPAttentionNetwork, TSPAttentionPolicy


def _model(n: int = 8, **kw) -> R2Zero:
    env = TSPEnv(n_cities=n, reward="nn_ratio")
    kw = {"n_simulations": 4, "batch_size": 8, "seed": 0, **kw}
    return R2Zero("TSPAttentionPolicy", env, policy_kwargs={"embed_dim": 16, "head_dim": 16, "n_heads": 4}, **kw)


def _observations(n: int, k: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A batch of observations of random partial tours (``k >= n`` slots, padding rows zero)."""
    rng = np.random.default_rng(seed)
    env = TSPEnv(n_cities=k)
    acts, masks, cities = [], [], []
    for _ in range(3):
        obs, _ = env.reset(options={"coords": generate_coords(n, rng)})
        for _ in range(int(rng.integers(0, n - 1))):
            obs, *_ = env.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
        acts.append(obs["actions"]), masks.append(obs["action_mask"]), cities.append(obs["item_features"])
    return np.stack(acts), np.stack(masks), np.stack(cities)


@pytest.mark.parametrize("n,k,seed", [(8, 8, 0), (10, 10, 1), (6, 9, 2)])
def test_permuting_the_cities_permutes_the_logits(n, k, seed):
    th.manual_seed(seed)
    net = TSPAttentionNetwork(16, 5, embed_dim=32, n_heads=4, n_encoder_layers=2, head_dim=16).eval()
    a, m, c = _observations(n, k, seed)
    perm = np.random.default_rng(seed).permutation(k)
    with th.no_grad():
        logits, value = net(th.as_tensor(a), th.as_tensor(m), th.as_tensor(c))
        logits_p, value_p = net(th.as_tensor(a[:, perm]), th.as_tensor(m[:, perm]), th.as_tensor(c[:, perm]))
    valid = m[:, perm]
    np.testing.assert_allclose(logits_p.numpy()[valid], logits.numpy()[:, perm][valid], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(value_p.numpy(), value.numpy(), rtol=1e-4, atol=1e-5)
    assert np.all(logits.numpy()[~m] == np.finfo(np.float32).min)


def test_padding_rows_change_nothing():
    th.manual_seed(0)
    net = TSPAttentionNetwork(16, 5, embed_dim=16, n_heads=2, n_encoder_layers=1, head_dim=8).eval()
    env, big = TSPEnv(n_cities=6), TSPEnv(n_cities=9)
    coords = generate_coords(6, np.random.default_rng(3))
    o1, _ = env.reset(options={"coords": coords})
    o2, _ = big.reset(options={"coords": coords})
    with th.no_grad():
        l1, v1 = net(*(th.as_tensor(o1[key][None]) for key in ("actions", "action_mask", "item_features")))
        l2, v2 = net(*(th.as_tensor(o2[key][None]) for key in ("actions", "action_mask", "item_features")))
    np.testing.assert_allclose(l2.numpy()[0, :6], l1.numpy()[0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(v2.numpy(), v1.numpy(), rtol=1e-5, atol=1e-6)


def test_it_trains_saves_loads_and_searches(tmp_path):
    model = _model(8)
    assert isinstance(model.policy, TSPAttentionPolicy)
    model.learn(total_timesteps=40)
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = R2Zero.load(path)
    assert isinstance(loaded.policy, TSPAttentionPolicy)
    coords = generate_coords(8, np.random.default_rng(5))
    res = model.solve(coords, n_simulations=4)
    assert not check_tour(res["tour"], 8)
    again = loaded.solve(coords, n_simulations=4)
    assert again["tour"] == res["tour"]
    found = search_tour(loaded, coords, n_simulations=2, n_transforms=2)
    assert not check_tour(found.tour, 8) and found.length <= min(found.played) + 1e-12


def test_evaluate_numpy_needs_the_cities():
    model = _model(6)
    env = TSPEnv(n_cities=6)
    obs, _ = env.reset(seed=0)
    priors, values = model.policy.evaluate_numpy(obs["actions"][None], obs["action_mask"][None], obs["item_features"][None])
    assert priors.shape == (1, 6) and priors[0, 0] == 0 and priors.sum() == pytest.approx(1.0)
    assert -1 <= values[0] <= 1
    with pytest.raises(ValueError, match="cities"):
        model.policy.evaluate_numpy(obs["actions"][None], obs["action_mask"][None])

"""R2Zero on TSP-v0: a tiny run on 6 cities beats the untrained network; solve takes envs, states and coordinate
arrays; the model's problem is read from its observation space; load_model refuses a model of another problem."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_r2.envs.tsp import TSPEnv, check_tour, generate_coords, tour_length
from sb3_r2.problems import space_problem
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.inference import greedy_tour, load_model

SMALL = dict(policy_kwargs={"embed_dim": 32, "head_dim": 32}, n_parallel_games=20, batch_size=64, seed=0)


def mean_greedy_length(model: R2Zero, instances: list[np.ndarray]) -> float:
    return float(np.mean([greedy_tour(model, c)[1] for c in instances]))


@pytest.fixture(scope="module")
def trained() -> tuple[R2Zero, float]:
    # Gumbel search: its policy targets improve on the network even with few simulations (Danihelka et al. 2022);
    # PUCT-8 moved the greedy tours of this run 3% in the same games, Gumbel-16 7%
    env = TSPEnv(n_cities=6, reward="nn_ratio")
    model = R2Zero("SetPolicy", env, search="gumbel", n_simulations=16, episodes_per_iteration=20, gradient_steps=40, **SMALL)
    instances = [generate_coords(6, np.random.default_rng(1000 + k)) for k in range(40)]
    before = mean_greedy_length(model, instances)
    model.learn(20 * 20 * 5)  # 20 iterations of 20 games of 5 moves
    return model, before


def test_tiny_tsp6_run_beats_the_untrained_network(trained):
    model, before = trained
    instances = [generate_coords(6, np.random.default_rng(1000 + k)) for k in range(40)]
    after = mean_greedy_length(model, instances)
    assert after < 0.95 * before, (before, after)  # measured: 2.690 -> 2.500 (optimum 2.278)


def test_solve_takes_envs_states_and_coordinates(trained, tmp_path):
    model, _ = trained
    assert model.env_reward == "nn_ratio"
    assert space_problem(model.observation_space) == {"problem": "tsp", "n_cities": 6}
    coords = [generate_coords(n, np.random.default_rng(n)) for n in (4, 6)]
    out = model.solve(coords, n_simulations=16)
    for c, res in zip(coords, out):
        assert check_tour(res["tour"], len(c)) == [] and res["length"] == pytest.approx(tour_length(c, res["tour"]))
    env = TSPEnv(n_cities=6, reward="nn_ratio")
    states = []
    for c in coords:
        env.reset(options={"coords": c})
        states.append(env.get_state())
    by_state = model.solve(env, states=states, n_simulations=16)
    assert [r["info"]["tour"] for r in by_state] == [r["tour"] for r in out]  # deterministic, same states
    env.reset(options={"coords": coords[1]})
    one = model.solve(env, n_simulations=16)  # from the env's current state
    assert one["info"]["tour"] == out[1]["tour"]
    path = tmp_path / "tsp6.zip"
    model.save(path)
    loaded = load_model(str(path), problem="tsp")
    assert loaded.env_reward == "nn_ratio"
    with pytest.raises(ValueError, match="was trained on tsp, not binpack"):
        load_model(str(path), 2)

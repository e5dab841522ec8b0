"""The saved TSP ranking threshold on the scale of the network's own tours (sb3_r2.r2zero.threshold_calibration)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_r2.envs.tsp import TSPEnv
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.threshold_calibration import calibrate_threshold, greedy_returns


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    env = TSPEnv(n_cities=8, reward="nn_ratio")
    model = R2Zero(
        "SetPolicy",
        env,
        n_simulations=4,
        search="gumbel",
        max_considered_actions=4,
        batch_size=16,
        reward_buffer_size=100,
        seed=0,
        policy_kwargs={"embed_dim": 16, "head_dim": 16},
    )
    model.learn(total_timesteps=400)
    return model


def test_the_saved_threshold_ranks_about_the_intended_share_of_its_own_tours(trained, tmp_path):
    calibrate_threshold(trained, 8)
    path = tmp_path / "m.zip"
    trained.save(path)
    loaded = R2Zero.load(path)
    thr = loaded.reward_buffer.threshold()
    # fresh instances, none of those the buffer was filled from
    own = greedy_returns(loaded, 8, 300, seed=10_000)
    share = float(np.mean(own > thr))
    intended = 1 - loaded.percentile / 100
    assert abs(share - intended) < 0.1, (share, intended)


def test_calibration_replaces_the_whole_buffer(trained):
    calibrate_threshold(trained, 8, seed=5)
    values = trained.reward_buffer.values
    assert len(values) == trained.reward_buffer.buffer_size
    np.testing.assert_array_equal(values, greedy_returns(trained, 8, len(values), seed=5))


def test_a_rank_free_model_has_no_threshold_to_calibrate():
    model = R2Zero("SetPolicy", TSPEnv(n_cities=5), percentile=None, seed=0, policy_kwargs={"embed_dim": 8, "head_dim": 8})
    with pytest.raises(ValueError, match="Rank-Free"):
        calibrate_threshold(model, 5)


@pytest.mark.parametrize("mode", ["greedy", "self-play"])
def test_train_cli_saves_the_calibrated_buffer_by_default(tmp_path, mode):
    from sb3_r2.experiments.cli import main

    path = tmp_path / "m.zip"
    argv = ["train", "--env", "TSP-v0", "--n-items", "5", "--total-timesteps", "20", "--simulations", "2"]
    argv += ["--reward-buffer-size", "10", "--batch-size", "4", "--embed-dim", "8", "--head-dim", "8"]
    argv += ["--tsp-threshold", mode, "--save", str(path)]
    assert main(argv) == 0
    model = R2Zero.load(path)
    greedy = greedy_returns(model, 5, 10, seed=0x7459)
    same = np.array_equal(model.reward_buffer.values, greedy)
    assert same == (mode == "greedy")

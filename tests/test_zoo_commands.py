"""``python -m sb3_r2.zoo record_video``, ``train -optimize`` (an Optuna sampler per algorithm) and the one-line
refusal of ``--vec-env subproc`` with r2zero."""

from __future__ import annotations

import csv

import optuna
import pytest

pytest.importorskip("rl_zoo3", reason="the zoo extra: pip install sb3-r2[zoo]")

from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER  # noqa: E402

from sb3_r2.envs import BinPackEnv  # noqa: E402
from sb3_r2.zoo import main, register_algos  # noqa: E402

#: tiny runs; n_items=4 only in the hyperparameters, so every env the zoo builds gets it only through this package
TINY = {
    "ppo_mask": ["n_envs:2"],
    "r2zero": [
        "n_simulations:4",
        "episodes_per_iteration:4",
        "n_parallel_games:4",
        "policy_kwargs:dict(embed_dim=16,n_layers=1,head_dim=16)",
    ],
}


def _train(algo: str, logs, *extra: str) -> list[str]:
    argv = ["train", "--algo", algo, "--env", "BinPack2D-v0", "--seed", "0", "-f", str(logs), "--verbose", "0"]
    return [*argv, *extra, "-params", "env_kwargs:dict(n_items=4)", *TINY[algo]]


@pytest.mark.parametrize("algo", ["ppo_mask", "r2zero"])
def test_record_video_writes_an_mp4_of_the_trained_model(algo, tmp_path, capsys):
    logs = tmp_path / "logs"
    small = ["n_steps:64", "batch_size:64", "n_epochs:1"] if algo == "ppo_mask" else ["gradient_steps:2", "batch_size:8"]
    assert main([*_train(algo, logs, "-n", "64"), *small]) == 0
    assert main(["record_video", "--algo", algo, "--env", "BinPack2D-v0", "-f", str(logs), "-n", "12"]) == 0
    videos = list((logs / algo / "BinPack2D-v0_1" / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


@pytest.mark.parametrize("algo", ["ppo_mask", "r2zero"])
def test_optimize_samples_and_scores_a_trial(algo, tmp_path):
    logs = tmp_path / "logs"
    flags = ["-n", "64", "-optimize", "--n-trials", "1", "--sampler", "random", "--pruner", "none", "--n-evaluations", "1"]
    assert main(_train(algo, logs, *flags, "--eval-episodes", "2", "--no-optim-plots")) == 0
    (report,) = (logs / algo).glob("report_BinPack2D-v0_1-trials-64-random-none_*.csv")
    (row,) = csv.DictReader(report.open())
    assert row["state"] == "COMPLETE" and 0 < float(row["value"]) <= 1  # a mean C*/C of whole, legal games


@pytest.mark.parametrize("algo", ["ppo_mask", "r2zero"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_sampled_trial_builds_the_algorithm_and_converts_back(algo, seed):
    algos = register_algos()
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed)).ask()
    params = HYPERPARAMS_SAMPLER[algo](trial, 0, 1, {})
    assert HYPERPARAMS_CONVERTER[algo](trial.params) == params  # the zoo's --trial-id / best-trial reuse
    assert "gamma" not in params and "n_simulations" not in params  # left to the hyperparameter file
    algos[algo]("MultiInputPolicy" if algo == "ppo_mask" else "SetPolicy", BinPackEnv(dim=2, n_items=4), **params)


@pytest.mark.parametrize("flags", [["--vec-env", "subproc"], ["--vec-env=subproc"]])
def test_subproc_with_r2zero_is_one_line(flags, tmp_path, capsys):
    assert main([*_train("r2zero", tmp_path, "-n", "64"), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("python -m sb3_r2.zoo train: error: --vec-env subproc does not work with r2zero")
    assert not (tmp_path / "r2zero").exists()  # refused before anything ran


def test_record_video_without_moviepy_says_what_to_install(monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "moviepy" else real(name, *a))
    assert main(["record_video", "--algo", "ppo_mask", "--env", "BinPack2D-v0"]) == 2
    err = capsys.readouterr().err
    assert err == 'python -m sb3_r2.zoo record_video: error: moviepy is not installed: pip install "sb3-r2[video]"\n'

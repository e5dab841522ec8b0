"""What ``python -m sb3_r2.zoo train --algo r2zero`` leaves behind works with the tools a zoo user reaches for next:
its Monitor file holds the self-play games (``rl_zoo3.plots.plot_train`` draws them), and a ``lin_1e-3`` learning
rate leaves a model that ``sb3-r2 solve --model`` loads without ``--trust-pickle``."""

from __future__ import annotations

import sys
import warnings

import pytest

pytest.importorskip("rl_zoo3", reason="the zoo extra: pip install sb3-r2[zoo]")

import matplotlib  # noqa: E402
from stable_baselines3.common.monitor import load_results  # noqa: E402

from sb3_r2 import R2Zero  # noqa: E402
from sb3_r2.experiments.cli import main as sb3_r2_main  # noqa: E402
from sb3_r2.zoo import main  # noqa: E402

matplotlib.use("Agg")
from matplotlib import pyplot as plt  # noqa: E402

TINY = [
    "n_simulations:4",
    "episodes_per_iteration:4",
    "n_parallel_games:4",
    "gradient_steps:2",
    "batch_size:8",
    "policy_kwargs:dict(embed_dim=16,n_layers=1,head_dim=16)",
    "env_kwargs:dict(n_items=4)",
    "learning_rate:'lin_1e-3'",
]


def test_zoo_run_monitor_file_plot_and_solve(tmp_path, monkeypatch, capsys):
    logs = tmp_path / "logs"
    train = ["train", "--algo", "r2zero", "--env", "BinPack2D-v0", "-n", "64", "--seed", "0", "-f", str(logs)]
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*is pickled.*")  # R2Zero.save's warning for a pickled schedule
        assert main([*train, "--eval-freq", "-1", "--verbose", "0", "-params", *TINY]) == 0
    run = logs / "r2zero" / "BinPack2D-v0_1"
    rows = load_results(str(run))
    assert len(rows) == 64 // 4 and (rows["l"] == 4).all() and ((rows["r"] > 0) & (rows["r"] <= 1)).all()

    pytest.importorskip("seaborn")
    from rl_zoo3.plots.plot_train import plot_train

    plt.close("all")
    monkeypatch.setattr(sys, "argv", ["plot_train", "-a", "r2zero", "-e", "BinPack2D-v0", "-f", str(logs), "-w", "4"])
    monkeypatch.setattr(plt, "show", lambda: None)
    plot_train()
    lines = plt.gcf().axes[0].get_lines()
    assert len(lines) == 1 and len(lines[0].get_xdata()) == len(rows) - 3
    plt.close("all")

    model_path = run / "BinPack2D-v0.zip"
    loaded = R2Zero.load(model_path, device="cpu")
    assert type(loaded.learning_rate).__name__ == "SimpleLinearSchedule" and loaded.learning_rate(0.5) == 0.5e-3
    inst, out = tmp_path / "inst.json", tmp_path / "out.json"
    assert sb3_r2_main(["generate", "--dim", "2", "--n-items", "4", "--count", "1", "--out", str(inst)]) == 0
    capsys.readouterr()
    argv = ["solve", "--method", "r2", "--model", str(model_path), "--instances", str(inst), "--simulations", "2"]
    assert sb3_r2_main([*argv, "--quiet", "--out", str(out)]) == 0, capsys.readouterr().err
    assert out.is_file()

"""The threshold ablation (sec. 5.1, fig. 2-3): recorder, CSV/figures, resuming, argument errors."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch as th

from sb3_r2.ablation import (
    REWARD_BINS,
    GameRewardRecorder,
    parse_percentile,
    read_curves,
    reward_shares,
    run_ablation,
    setting_label,
)
from sb3_r2.cli import main

th.set_num_threads(1)

TINY = dict(total_timesteps=36, n_simulations=2, episodes_per_iteration=3, gradient_steps=2, batch_size=8, n_items=6)


@pytest.mark.parametrize(
    ("text", "expected"), [("none", None), ("Rank-Free", None), (None, None), ("75", 75.0), (50, 50.0), ("62.5", 62.5)]
)
def test_parse_percentile(text, expected):
    assert parse_percentile(text) == expected


@pytest.mark.parametrize("text", ["abc", "0", "100", "-5", True, ""])
def test_parse_percentile_rejects(text):
    with pytest.raises(ValueError, match="percentile"):
        parse_percentile(text)


@pytest.mark.parametrize(("pct", "label"), [(None, "rank-free"), (75.0, "rank-75"), (62.5, "rank-62.5")])
def test_setting_label(pct, label):
    assert setting_label(pct) == label


@pytest.mark.parametrize(
    ("rewards", "expected"),
    [([1.0, 1.0, 0.96, 0.5], [0.5, 0.25, 0, 0, 0, 0.25]), ([0.9, 0.85, 0.8], [0, 0, 1 / 3, 1 / 3, 1 / 3, 0]), ([], [0] * 6)],
)
def test_reward_shares(rewards, expected):
    assert reward_shares(rewards) == pytest.approx(expected)
    assert len(expected) == len(REWARD_BINS)


def test_quick_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "abl"
    assert main(["ablation", "--quick", "--out", str(out), "--percentiles", "none", "75"]) == 0
    for name in ("curves.csv", "curves_rank-free.csv", "curves_rank-75.csv", "learning_curves.png", "reward_proportions.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"
    rows = read_curves(out / "curves.csv")
    assert {r["setting"] for r in rows} == {"rank-free", "rank-75"}
    assert [r["percentile"] for r in rows if r["setting"] == "rank-free"] == [None, None]  # 80 moves = 2 iterations
    for r in rows:
        assert r["games"] == 4 and 0 < r["mean_reward"] <= 1 and 0 <= r["optimality"] <= 1
        assert sum(r[f"share_{b[0]}"] for b in REWARD_BINS) == pytest.approx(1.0)
    assert "rank-75: 2 iterations" in capsys.readouterr().out


def test_resume_skips_finished_settings(tmp_path, monkeypatch):
    first = run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **TINY)
    before = (tmp_path / "curves_rank-free.csv").read_bytes()

    def no_training(*args, **kwargs):
        raise AssertionError("a finished setting was recomputed")

    from sb3_r2.r2zero import R2Zero

    monkeypatch.setattr(R2Zero, "learn", no_training)
    again = run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **TINY)
    assert (tmp_path / "curves_rank-free.csv").read_bytes() == before
    assert [r["mean_reward"] for r in again["rank-free"]] == [r["mean_reward"] for r in first["rank-free"]]
    with pytest.raises(AssertionError, match="recomputed"):  # a new setting does train
        run_ablation(tmp_path, percentiles=["none", 90], figures=False, verbose=0, **TINY)


def test_recorder_matches_the_games_played(tmp_path):
    res = run_ablation(tmp_path, percentiles=[50], figures=False, verbose=0, **TINY)
    rows = res["rank-50"]
    assert len(rows) == 2 and [r["timesteps"] for r in rows] == [18, 36]
    with open(tmp_path / "curves_rank-50.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 2
    import gymnasium as gym

    from sb3_r2.r2zero import R2Zero

    model = R2Zero("SetPolicy", gym.make("sb3_r2:BinPack2D-v0", n_items=6), n_simulations=2, episodes_per_iteration=3, seed=0)
    rec = GameRewardRecorder()
    model.learn(18, callback=rec, log_interval=0)
    assert len(rec.rewards) == 1 and len(rec.rewards[0]) == 3
    assert rec.rows[0]["mean_reward"] == pytest.approx(np.mean(rec.rewards[0]))
    assert rec.rows[0]["optimality"] == pytest.approx(np.mean(np.isclose(rec.rewards[0], 1.0)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"percentiles": []}, "at least one"),
        ({"percentiles": [75, "75"]}, "distinct"),
        ({"percentiles": [120]}, "percentile"),
        ({"total_timesteps": 0}, "total_timesteps"),
        ({"n_simulations": 1.5}, "n_simulations"),
        ({"dim": 4}, "dim"),
        ({"learning_rate": 0.0}, "learning_rate"),
    ],
)
def test_bad_arguments_raise(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_ablation(tmp_path, **{**TINY, "percentiles": ["none"], **kwargs})


def test_other_settings_in_same_folder_refused(tmp_path):
    run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **TINY)
    with pytest.raises(ValueError, match="other settings"):
        run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **{**TINY, "seed": 1})


@pytest.mark.parametrize("argv", [["--percentiles", "150"], ["--percentiles", "abc"], ["--total-timesteps", "0"]])
def test_cli_bad_flags(tmp_path, argv):
    with pytest.raises(SystemExit):
        main(["ablation", "--out", str(tmp_path), *argv])

"""The threshold ablation (sec. 5.1, fig. 2-3): recorder, CSV/figures, resuming, argument errors, several seeds."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch as th

from sb3_r2.experiments.ablation import (
    ABLATION_CONFIG,
    REWARD_BINS,
    GameRewardRecorder,
    parse_percentile,
    plot_learning_curves_seeds,
    read_curves,
    read_summary,
    reward_shares,
    run_ablation,
    run_ablation_seeds,
    seed_folder,
    setting_label,
    summarize_seeds,
)
from sb3_r2.experiments.cli import main

th.set_num_threads(1)

TINY_CONFIG = dataclasses.replace(ABLATION_CONFIG, n_simulations=2, episodes_per_iteration=3, gradient_steps=2, batch_size=8)
TINY = dict(total_timesteps=36, n_items=6, config=TINY_CONFIG)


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
        ({"dim": 4}, "dim"),
        ({"config": {"learning_rate": 0.0}}, "learning_rate"),
        ({"config": {"learning_rate": lambda progress: 1e-3}}, "learning_rate"),
        ({"config": {"temperature": lambda t: 1.0}}, "temperature must be a number"),
        ({"config": {"n_simulations": 2, "c_puct": 2.0}, "dim": 4}, "dim"),
        ({"config": {"n_simulations": 2}.items()}, "config must be an R2ZeroConfig"),
    ],
)
def test_bad_arguments_raise(tmp_path, kwargs, match):
    if isinstance(kwargs.get("config"), dict):  # the config's fields replaced
        kwargs = {**kwargs, "config": dataclasses.replace(TINY_CONFIG, **kwargs["config"])}
    with pytest.raises(ValueError, match=match):
        run_ablation(tmp_path, **{**TINY, "percentiles": ["none"], **kwargs})
    assert not (tmp_path / "settings.json").exists()


def test_a_bad_setting_fails_in_the_config():
    with pytest.raises(ValueError, match="n_simulations"):
        dataclasses.replace(TINY_CONFIG, n_simulations=1.5)


class _Trained(Exception):
    """Raised instead of training: the folder's settings are written by then."""


def _stop_training(*args, **kwargs):
    raise _Trained


def test_settings_json_records_the_config(tmp_path, monkeypatch):
    """The recorded keys in their order, the config's own values, and any other field set otherwise than the
    ablation's defaults; a folder is not resumed with another config."""
    from sb3_r2.r2zero import R2Zero

    monkeypatch.setattr(R2Zero, "learn", _stop_training)
    with pytest.raises(_Trained):
        run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **TINY)
    settings = json.loads((tmp_path / "settings.json").read_text())
    assert list(settings) == [
        "total_timesteps",
        "n_simulations",
        "episodes_per_iteration",
        "seed",
        "dim",
        "n_items",
        "reward_buffer_size",
        "replay_games",
        "batch_size",
        "gradient_steps",
        "learning_rate",
    ]
    assert settings["n_simulations"] == 2 and settings["batch_size"] == 8 and settings["learning_rate"] == 1e-3
    other = dataclasses.replace(TINY_CONFIG, c_puct=2.0)
    with pytest.raises(ValueError, match="other settings.*c_puct"):
        run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **{**TINY, "config": other})
    with pytest.raises(_Trained):
        run_ablation(tmp_path / "b", percentiles=["none"], figures=False, verbose=0, **{**TINY, "config": other})
    assert json.loads((tmp_path / "b" / "settings.json").read_text())["c_puct"] == 2.0


def test_other_settings_in_same_folder_refused(tmp_path):
    run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **TINY)
    with pytest.raises(ValueError, match="other settings"):
        run_ablation(tmp_path, percentiles=["none"], figures=False, verbose=0, **{**TINY, "seed": 1})


@pytest.mark.parametrize("argv", [["--percentiles", "150"], ["--percentiles", "abc"], ["--total-timesteps", "0"]])
def test_cli_bad_flags(tmp_path, argv):
    with pytest.raises(SystemExit):
        main(["ablation", "--out", str(tmp_path), *argv])


# ---------------------------------------------------------------------- several seeds
def _no_training(*args, **kwargs):
    raise AssertionError("a finished seed/setting was recomputed")


def test_seeds_summary_is_the_mean_over_the_seed_csvs(tmp_path):
    runs, summary = run_ablation_seeds(tmp_path, seeds=[0, 1, 2], percentiles=["none", 75], figures=False, verbose=0, **TINY)
    assert list(runs) == [0, 1, 2]
    for s in (0, 1, 2):
        assert json.loads((seed_folder(tmp_path, s) / "settings.json").read_text())["seed"] == s
    assert "seed" not in json.loads((tmp_path / "settings.json").read_text())
    on_disk = read_summary(tmp_path / "summary.csv")
    assert [(r["setting"], r["block"]) for r in on_disk] == [("rank-free", 1), ("rank-75", 1)]  # 2 iterations, 1 block
    for row, mem in zip(on_disk, summary):
        assert row["mean_reward_mean"] == pytest.approx(mem["mean_reward_mean"])
        label = row["setting"]
        per_seed = [read_curves(seed_folder(tmp_path, s) / f"curves_{label}.csv") for s in (0, 1, 2)]
        assert [len(rows) for rows in per_seed] == [2, 2, 2]
        for key in ("mean_reward", "optimality", "share_<0.8", "share_1.0"):
            block_means = [np.mean([r[key] for r in rows]) for rows in per_seed]  # every iteration has 3 games
            assert row[f"{key}_mean"] == pytest.approx(np.mean(block_means)), key
            assert row[f"{key}_std"] == pytest.approx(np.std(block_means, ddof=1)), key
        assert [float(v) for v in row["mean_reward_per_seed"].split()] == pytest.approx(
            [np.mean([r["mean_reward"] for r in rows]) for rows in per_seed]
        )
        assert row["n_seeds"] == 3 and row["seeds"] == "0 1 2"
        assert (row["first_iteration"], row["last_iteration"]) == (1, 2)
    # the seeds are different runs (else the std over seeds would say nothing)
    free = [[r["mean_reward"] for r in read_curves(seed_folder(tmp_path, s) / "curves_rank-free.csv")] for s in (0, 1)]
    assert free[0] != free[1]
    md = (tmp_path / "summary.md").read_text()
    r0 = on_disk[0]
    assert f"| 1-2 | {r0['mean_reward_mean']:.3f} ± {r0['mean_reward_std']:.3f} |" in md


def test_summarize_seeds_blocks_by_iteration(tmp_path):
    runs, _ = run_ablation_seeds(tmp_path, seeds=[0, 1], percentiles=[50], figures=False, verbose=0, **TINY)
    blocks = summarize_seeds(runs, block=1)
    assert [(r["first_iteration"], r["last_iteration"]) for r in blocks] == [(1, 1), (2, 2)]
    for b, row in enumerate(blocks):
        values = [runs[s]["rank-50"][b]["optimality"] for s in (0, 1)]
        assert row["optimality_mean"] == pytest.approx(np.mean(values))
    one = summarize_seeds({0: runs[0]})
    assert one[0]["mean_reward_mean"] == pytest.approx(np.mean([r["mean_reward"] for r in runs[0]["rank-50"]]))
    assert np.isnan(one[0]["mean_reward_std"])  # one seed: no spread
    with pytest.raises(ValueError, match="iterations"):
        summarize_seeds({0: runs[0], 1: {"rank-50": runs[1]["rank-50"][:1]}})
    with pytest.raises(ValueError, match="no setting"):
        summarize_seeds({0: runs[0], 1: {}})
    with pytest.raises(ValueError, match="band"):
        plot_learning_curves_seeds(runs, tmp_path / "x.png", band="iqr")


def test_seeds_resume_skips_finished_seeds(tmp_path, monkeypatch):
    from sb3_r2.r2zero import R2Zero

    run_ablation_seeds(tmp_path, seeds=[0], percentiles=["none"], figures=False, verbose=0, **TINY)
    before = (seed_folder(tmp_path, 0) / "curves_rank-free.csv").read_bytes()
    # a single-seed run copied in as seed_1 is used as it is
    single = tmp_path.parent / f"{tmp_path.name}_single"
    run_ablation(single, percentiles=["none"], seed=1, figures=False, verbose=0, **TINY)
    shutil.copytree(single, seed_folder(tmp_path, 1))
    monkeypatch.setattr(R2Zero, "learn", _no_training)
    runs, summary = run_ablation_seeds(tmp_path, seeds=[0, 1], percentiles=["none"], figures=False, verbose=0, **TINY)
    assert (seed_folder(tmp_path, 0) / "curves_rank-free.csv").read_bytes() == before
    assert summary[0]["n_seeds"] == 2
    copied = read_curves(single / "curves_rank-free.csv")
    assert [r["mean_reward"] for r in runs[1]["rank-free"]] == [r["mean_reward"] for r in copied]
    with pytest.raises(AssertionError, match="recomputed"):  # a new seed does train
        run_ablation_seeds(tmp_path, seeds=[0, 1, 2], percentiles=["none"], figures=False, verbose=0, **TINY)


def test_seeds_other_settings_refused_before_training(tmp_path, monkeypatch):
    from sb3_r2.r2zero import R2Zero

    run_ablation(seed_folder(tmp_path, 1), percentiles=["none"], seed=1, figures=False, verbose=0, **TINY)
    monkeypatch.setattr(R2Zero, "learn", _no_training)
    bigger = {**TINY, "total_timesteps": 54}
    with pytest.raises(ValueError, match=r"seed_1 holds an ablation with other settings .*total_timesteps"):
        run_ablation_seeds(tmp_path, seeds=[0, 1], percentiles=["none"], figures=False, verbose=0, **bigger)
    assert not seed_folder(tmp_path, 0).exists()  # seed 0 was not started
    single = tmp_path / "single"  # a single-seed folder (its settings.json has a "seed")
    single.mkdir()
    (single / "settings.json").write_text((seed_folder(tmp_path, 1) / "settings.json").read_text())
    with pytest.raises(ValueError, match="single-seed"):
        run_ablation_seeds(single, seeds=[0], percentiles=["none"], figures=False, verbose=0, **TINY)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seeds": []}, "at least one seed"),
        ({"seeds": [1, 1]}, "distinct"),
        ({"seeds": [-1]}, "seed must be an integer >= 0"),
        ({"seeds": [0.5]}, "seed must be an integer"),
        ({"seeds": 3}, "sequence"),
        ({"seeds": [0], "seed": 3}, "seeds="),
        ({"seeds": [0], "block": 0}, "block"),
        ({"seeds": [0], "simulations": 3}, "unknown"),
        ({"seeds": [0], "percentiles": []}, "at least one setting"),
        ({"seeds": [0], "total_timesteps": 0}, "total_timesteps"),
    ],
)
def test_seeds_bad_arguments_raise(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_ablation_seeds(tmp_path / "abl", **{**TINY, "percentiles": ["none"], "verbose": 0, **kwargs})
    assert not (tmp_path / "abl").exists()  # nothing written


def test_quick_cli_seeds(tmp_path, capsys):
    out = tmp_path / "abl"
    assert main(["ablation", "--quick", "--out", str(out), "--seeds", "3", "5", "--percentiles", "none"]) == 0
    for name in ("summary.md", "summary.csv", "learning_curves.png", "reward_proportions.png", "seed_3/curves.csv"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in out.glob("seed_*")) == ["seed_3", "seed_5"]
    assert "rank-free: iterations 1-2 over 2 seeds" in capsys.readouterr().out
    assert main(["ablation", "--quick", "--out", str(out / "seed_3"), "--seeds", "3"]) == 2  # a single-seed folder
    assert "single-seed" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--seeds"], ["--seeds", "-1"], ["--seeds", "a"], ["--seed", "0", "--seeds", "1"]])
def test_cli_bad_seeds(tmp_path, argv):
    with pytest.raises(SystemExit):
        main(["ablation", "--quick", "--out", str(tmp_path), *argv])  # --quick: a missed error costs seconds

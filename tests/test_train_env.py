"""The env of ``sb3-r2 train``: an unknown ``--env`` is one line, and a checkpoint's ``progress.json`` cannot make
gymnasium import a module (only registered ids without a module prefix, unless ``--env`` names the same id)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sb3_r2.experiments.cli import main
from sb3_r2.experiments.train_env import DEFAULT_ENV, make_train_env, settings_from_record, spent_from_record

TINY = ["--n-items", "3", "--simulations", "2", "--total-timesteps", "6", "--verbose", "0"]


def train_cli(tmp_path, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sb3_r2", "train", *TINY, "--save", str(tmp_path / "m.zip"), *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**os.environ, **(env or {})},
    )


def fake_checkpoint(folder, **record) -> str:
    """A checkpoint folder whose record names ``record`` (its model and replay files exist, as read() checks)."""
    folder.mkdir()
    (folder / "iter-000001.zip").write_bytes(b"x")
    (folder / "iter-000001.replay.npz").write_bytes(b"x")
    full = {"format": 1, "iteration": 1, "num_timesteps": 3, "model": "iter-000001.zip", "replay": "iter-000001.replay.npz"}
    (folder / "progress.json").write_text(json.dumps({**full, **record}))
    return str(folder)


@pytest.mark.parametrize(
    "env_id, match",
    [
        ("NoSuch-v0", "--env NoSuch-v0: Environment `NoSuch` doesn't exist"),
        ("nosuchmodule_r2:Foo-v0", "--env nosuchmodule_r2:Foo-v0: No module named 'nosuchmodule_r2'"),
    ],
)
def test_an_unknown_env_is_one_line(tmp_path, env_id, match):
    r = train_cli(tmp_path, "--env", env_id)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and match in r.stderr, r.stderr
    assert not (tmp_path / "m.zip").exists()


def test_an_env_of_another_kind_is_one_line(capsys, tmp_path):
    assert main(["train", "--env", "CartPole-v1", *TINY, "--save", str(tmp_path / "m.zip")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--env CartPole-v1: not an environment R2Zero trains on here" in err


def test_progress_json_naming_a_module_imports_nothing(tmp_path):
    marker = tmp_path / "imported"
    (tmp_path / "r2evil.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    ckpt = fake_checkpoint(tmp_path / "m.ckpt", env="r2evil:Foo-v0", n_items=3, side=10)
    r = train_cli(tmp_path, "--resume", ckpt, env={"PYTHONPATH": str(tmp_path)})
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1, r.stderr
    assert "progress.json: its env 'r2evil:Foo-v0' has a module prefix" in r.stderr and "--env r2evil:Foo-v0" in r.stderr
    assert not marker.exists()  # the module never ran


@pytest.mark.parametrize(
    "record, match",
    [
        ({"env": "NotRegistered-v0"}, "its env 'NotRegistered-v0' is not a registered environment"),
        ({"env": "gymnasium.envs:CartPole-v1"}, "has a module prefix"),
        ({"env": 7}, "its env '7' is not an environment id"),
        ({"env": "BinPack2D-v0", "n_items": "10"}, "its n_items '10' is not a positive integer"),
        ({"env": "BinPack2D-v0", "side": True}, "its side 'True' is not a positive integer"),
        ({"env": "BinPack2D-v0", "n_items": 0}, "its n_items '0' is not a positive integer"),
    ],
)
def test_a_bad_record_is_refused_naming_its_file(record, match):
    with pytest.raises(ValueError, match=match) as e:
        settings_from_record(record, None, "c/progress.json")
    assert str(e.value).startswith("c/progress.json: ")


@pytest.mark.parametrize(
    "record, given, expected",
    [
        ({"env": "TSP-v0", "n_items": 5, "side": 10}, None, ("TSP-v0", 5, 10)),
        ({"env": "sb3_r2:BinPack3D-v0"}, None, ("sb3_r2:BinPack3D-v0", None, None)),
        ({"env": "mymodule:Mine-v0"}, "mymodule:Mine-v0", ("mymodule:Mine-v0", None, None)),  # the user's own choice
        ({}, None, (DEFAULT_ENV, None, None)),
    ],
)
def test_registered_or_user_given_envs_are_taken(record, given, expected):
    assert settings_from_record(record, given, "p.json") == expected


@pytest.mark.parametrize("value", ["12", float("nan"), -1.0, float("inf"), None])
def test_bad_seconds_in_the_record_are_refused_naming_its_file(value):
    with pytest.raises(ValueError, match="p.json: its cpu_s .* is not a finite number of seconds"):
        spent_from_record({"cpu_s": value}, ("cpu", "wall"), "p.json")
    assert spent_from_record({"cpu_s": 2}, ("cpu", "wall"), "p.json") == {"cpu": 2.0, "wall": 0.0}


def test_a_resumed_record_with_a_string_cpu_s_is_one_line(tmp_path, capsys):
    ckpt = fake_checkpoint(tmp_path / "m.ckpt", env="BinPack2D-v0", n_items=3, side=10, cpu_s="soon")
    assert main(["train", *TINY, "--save", str(tmp_path / "m.zip"), "--resume", ckpt]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "progress.json: its cpu_s 'soon'" in err, err


def test_make_train_env_builds_tsp_with_cities():
    env = make_train_env("TSP-v0", 5, 10, "nn_ratio")
    assert env.unwrapped.n_cities == 5 and env.unwrapped.reward == "nn_ratio"
    assert make_train_env("BinPack3D-v0", 4, 6, "length").unwrapped.n_items == 4

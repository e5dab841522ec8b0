"""``sb3-r2 train`` output paths: the checkpoint clean-up removes only the files the run wrote (its manifest), a
``--save`` inside the checkpoint folder is refused, and outputs that are one path once suffixes are added (or an
output that is an input) are refused before training."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_r2 import R2Zero
from sb3_r2.common.checkpoint import MANIFEST_NAME, TrainingCheckpoint
from sb3_r2.experiments.cli import main

# two iterations of a tiny run (3 games of 3 items each)
TINY = ["--env", "BinPack2D-v0", "--n-items", "3", "--simulations", "3", "--episodes-per-iteration", "3"]
TINY += ["--n-parallel-games", "2", "--gradient-steps", "2", "--batch-size", "4", "--embed-dim", "8", "--head-dim", "8"]
TINY += ["--seed", "3", "--verbose", "0", "--total-timesteps", "18"]


def train(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "sb3_r2", "train", *TINY, *argv]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def refused_before_training(proc: subprocess.CompletedProcess, *needles: str) -> None:
    err = proc.stderr.strip()
    assert proc.returncode == 2 and "\n" not in err and err.startswith("sb3-r2 train: error: "), proc.stderr
    assert "Traceback" not in err and "trained" not in proc.stdout
    for needle in needles:
        assert needle in err, err


def files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_the_checkpoint_clean_up_keeps_the_users_files(tmp_path):
    """The issue's folder: a user's notes, and a file of the sets' own pattern the run did not write."""
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "iter-notes.txt").write_text("mine")
    (runs / "iter-000999.zip").write_text("mine too")
    proc = train("--checkpoint-dir", "runs", "--save", "m.zip", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert files(runs) == ["iter-000999.zip", "iter-notes.txt"]  # the run's sets, record and manifest are gone
    assert (runs / "iter-notes.txt").read_text() == "mine" and (runs / "iter-000999.zip").read_text() == "mine too"
    assert R2Zero.load(tmp_path / "m.zip", device="cpu")._iteration == 2


def test_a_save_inside_the_checkpoint_folder_is_refused(tmp_path):
    """``--save cdir/iter-final.zip`` was written, then deleted with the checkpoint (exit 0)."""
    proc = train("--checkpoint-dir", "cdir", "--save", "cdir/iter-final.zip", cwd=tmp_path)
    refused_before_training(proc, "cdir/iter-final.zip is inside the checkpoint folder cdir")
    assert files(tmp_path) == []


def test_model_and_replay_at_one_path_are_refused(tmp_path):
    """``--save m.npz --save-replay m.npz`` replaced the model with the replay (exit 0)."""
    proc = train("--save", "m.npz", "--save-replay", "m.npz", cwd=tmp_path)
    refused_before_training(proc, "--save m.npz and --save-replay m.npz are one path")
    assert files(tmp_path) == []


def _no_training(*args, **kwargs):
    raise AssertionError("trained before checking the output paths")


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--save", "m", "--save-replay", "m.zip.npz"], None),  # no clash: m -> m.zip, m.zip.npz as given
        (["--save", "m", "--save-replay", "m.zip"], None),  # nor here: m.zip and m.zip.npz
        (["--save", "X.zip", "--checkpoint-dir", "X.zip"], "--save X.zip and --checkpoint-dir X.zip are one path"),
        (["--save", "X", "--checkpoint-dir", "X.zip"], "--save X.zip and --checkpoint-dir X.zip are one path"),
        (["--save", "X.zip", "--tensorboard-log", "X.zip"], "--save X.zip and --tensorboard-log X.zip are one path"),
        (["--save", "m.zip", "--save-replay", "tb", "--tensorboard-log", "tb.npz"], "--save-replay tb.npz and"),
        (["--save", "m.zip", "--checkpoint-dir", "tb", "--tensorboard-log", "tb"], "--checkpoint-dir tb and"),
        (["--save", "m.zip", "--save-replay", "link.npz"], "--save m.zip and --save-replay link.npz are one path"),
        (["--save", "m.zip", "--save-replay", "test.npz", "--eval-instances", "test.npz"], "which it would overwrite"),
        (["--save", "m.zip", "--save-replay", "sub/r.npz", "--checkpoint-dir", "sub"], "r.npz is inside the checkpoint"),
        (["--save", "m.zip", "--checkpoint-dir", "."], "--save m.zip is inside the checkpoint folder ."),
        (["--save", "m.zip", "--checkpoint-dir", ".", "--checkpoint-every", "0"], None),  # no checkpoint: no clean-up
    ],
)
def test_colliding_output_paths_are_refused_before_training(tmp_path, monkeypatch, capsys, argv, match):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "test.npz").write_text("{}")  # an instances file, whatever its name
    os.symlink("m.zip", tmp_path / "link.npz")  # a link to where the model goes (not written yet)
    before = files(tmp_path)
    monkeypatch.setattr(R2Zero, "learn", _no_training)
    if match is None:
        with pytest.raises(AssertionError, match="trained before"):
            main(["train", *TINY, *argv])
        return
    assert main(["train", *TINY, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sb3-r2 train: error: ") and match in err and err.count("\n") == 1, err
    assert files(tmp_path) == before  # refused before any folder was made


class _FakeModel:
    """What :meth:`TrainingCheckpoint.write` reads of a model, writing small files instead of a network."""

    def __init__(self, iteration: int) -> None:
        self._iteration, self.num_timesteps, self._episode_num = iteration, 9 * iteration, 3 * iteration

    def save(self, path) -> None:
        Path(path).write_bytes(b"model %d" % self._iteration)

    def save_replay_buffer(self, path) -> None:
        Path(path).write_bytes(b"replay %d" % self._iteration)


_NAME = st.text(alphabet="abcdefgijklmnoprstuvwxyz0123456789.-_", min_size=1, max_size=24).filter(
    lambda n: n not in (".", "..")
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    users=st.sets(st.one_of(_NAME, st.integers(0, 12).map(lambda k: f"iter-{k:06d}.zip")), max_size=6),
    iterations=st.lists(st.integers(1, 12), min_size=1, max_size=4, unique=True).map(sorted),
)
def test_checkpoint_sets_and_clean_up_never_touch_other_files(tmp_path_factory, users, iterations):
    """Whatever else the folder holds (names of the sets' own pattern too), write and remove leave it as it was,
    except for the names the run itself writes."""
    folder = tmp_path_factory.mktemp("ckpt")
    ours = {"progress.json", MANIFEST_NAME} | {f"iter-{k:06d}{x}" for k in iterations for x in (".zip", ".replay.npz")}
    users = {u for u in users if u not in ours}
    for u in users:
        (folder / u).write_text(f"user {u}")
    ckpt = TrainingCheckpoint(folder)
    for k in iterations:
        record = ckpt.write(_FakeModel(k))
        assert {p.name for p in folder.iterdir()} == users | {
            "progress.json",
            MANIFEST_NAME,
            record["model"],
            record["replay"],
        }
        assert set(json.loads((folder / MANIFEST_NAME).read_text())["files"]) == {record["model"], record["replay"]}
    ckpt.remove()
    assert {p.name for p in folder.iterdir()} == users if users else not folder.exists()
    assert all((folder / u).read_text() == f"user {u}" for u in users)


def test_a_set_listed_before_it_is_written_is_removed_after_a_kill(tmp_path, monkeypatch):
    """A kill between the model and the replay of a set: the next write (of a resumed run) removes the orphan."""
    ckpt = TrainingCheckpoint(tmp_path / "c")
    ckpt.write(_FakeModel(1))

    class _Killed(Exception):
        pass

    def killed(self, path):
        raise _Killed

    monkeypatch.setattr(_FakeModel, "save_replay_buffer", killed)
    with pytest.raises(_Killed):
        ckpt.write(_FakeModel(2))
    monkeypatch.undo()
    assert (ckpt.folder / "iter-000002.zip").exists() and ckpt.read()["iteration"] == 1
    ckpt.write(_FakeModel(3))
    assert sorted(p.name for p in ckpt.folder.iterdir()) == sorted(
        ["iter-000003.zip", "iter-000003.replay.npz", "progress.json", MANIFEST_NAME]
    )


@pytest.mark.parametrize(
    "manifest",
    [
        json.dumps({"format": 1, "files": ["notes.txt", "../precious.zip", "PRECIOUS", "iter-000001.zip"]}),
        json.dumps({"format": 1, "files": 5}),
        json.dumps({"files": {"notes.txt": 1}}),
        json.dumps(["notes.txt"]),
        "[" * 100_000,
        "not json",
    ],
)
def test_a_crafted_manifest_cannot_name_other_files(tmp_path, manifest):
    ckpt = TrainingCheckpoint(tmp_path / "c")
    ckpt.write(_FakeModel(1))
    (tmp_path / "c" / "notes.txt").write_text("mine")
    (tmp_path / "precious.zip").write_text("mine")
    (tmp_path / "c" / MANIFEST_NAME).write_text(manifest.replace("PRECIOUS", str(tmp_path / "precious.zip")))
    ckpt.remove()  # the set progress.json names goes; nothing the manifest names but a set file of this folder
    assert [p.name for p in (tmp_path / "c").iterdir()] == ["notes.txt"] and (tmp_path / "precious.zip").exists()

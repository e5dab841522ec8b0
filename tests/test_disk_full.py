"""A full disk: ``solve`` and ``train`` end with one line (exit 1), never a traceback or a torn partial line; ``train``
checks free space for one checkpoint set before training and, without checkpoints, keeps room for its final save.

The fake-``ENOSPC`` tests always run (a wrapper makes one write fail, as a full disk does); the tmpfs tests fill a real
file system and are skipped where no tmpfs can be mounted (``unshare -rm``: a mount namespace of their own)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sb3_r2 import R2Zero
from sb3_r2.baselines.runner import partial_path
from sb3_r2.common import disk_space
from sb3_r2.common.checkpoint import TrainingCheckpoint
from sb3_r2.envs import load_solutions
from sb3_r2.experiments.cli import main

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--env", "BinPack2D-v0", "--n-items", "3", "--simulations", "3", "--episodes-per-iteration", "3"]
TINY += ["--n-parallel-games", "2", "--gradient-steps", "2", "--batch-size", "4", "--embed-dim", "8", "--head-dim", "8"]
TINY += ["--seed", "3", "--verbose", "0"]
MOVES_PER_ITERATION = 9


def _run(code: str, *argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``sb3-r2 ARGV`` in a fresh process, after ``code`` (which fakes the full disk) has run in it."""
    prelude = textwrap.dedent(code) + "\nfrom sb3_r2.experiments.cli import console_main\nsys.exit(console_main())\n"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-c", "import sys\n" + prelude, *argv]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def one_line(proc: subprocess.CompletedProcess, status: int, *needles: str) -> str:
    err = proc.stderr.strip()
    assert proc.returncode == status and "\n" not in err and "Traceback" not in err, (proc.returncode, proc.stderr)
    for needle in needles:
        assert needle in err, err
    return err


def whole_lines(path: str) -> list[dict]:
    data = open(path, "rb").read()
    assert data.endswith(b"\n"), data[-200:]  # no torn last line
    return [json.loads(line) for line in data.splitlines()]


@pytest.fixture
def instances(tmp_path) -> str:
    path = tmp_path / "inst.json"
    assert main(["generate", "--dim", "2", "--n-items", "8", "--count", "5", "--seed", "4", "--out", str(path)]) == 0
    return str(path)


# the third append to a partial file writes half its line, then finds the disk full
_TORN_APPEND = """
import errno, os
real, seen = os.write, []
def write(fd, data):
    try:
        name = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        name = ""
    if name.endswith(".partial.jsonl"):
        seen.append(fd)
        if len(seen) == 3:
            real(fd, bytes(data[: len(data) // 2]))
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return real(fd, data)
os.write = write
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="the fake needs /proc")
def test_solve_on_a_full_disk_is_one_line_and_leaves_no_torn_line(tmp_path, instances):
    out = str(tmp_path / "o.json")
    argv = ["solve", "--method", "lego", "--instances", instances, "--out", out, "--quiet"]
    proc = _run(_TORN_APPEND, *argv)
    one_line(proc, 1, f"cannot write {partial_path(out)} (No space left on device)", f"kept in {partial_path(out)}")
    lines = whole_lines(partial_path(out))
    assert len(lines) == 3 and "format" in lines[0]  # the header and the two solutions before the failed append
    assert not os.path.exists(out) and not os.path.exists(out + ".lock")
    resumed = subprocess.run([sys.executable, "-m", "sb3_r2", *argv], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0 and "(2 kept from an earlier run)" in resumed.stdout, resumed.stderr
    ref = str(tmp_path / "ref.json")
    assert main(["solve", "--method", "lego", "--instances", instances, "--out", ref, "--quiet"]) == 0
    got, want = load_solutions(out)[2], load_solutions(ref)[2]
    assert [(s.id, s.positions.tolist(), s.reward) for s in got] == [(s.id, s.positions.tolist(), s.reward) for s in want]


# the second replay written (the second checkpoint's) finds the disk full
_FULL_AT_SECOND_REPLAY = """
import errno, os
import numpy as np
real, calls = np.savez, []
def savez(*args, **kwargs):
    calls.append(1)
    if len(calls) == 2:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return real(*args, **kwargs)
np.savez = savez
"""


def test_train_stops_at_a_checkpoint_that_finds_the_disk_full_and_resumes(tmp_path):
    total = str(4 * MOVES_PER_ITERATION)
    proc = _run(_FULL_AT_SECOND_REPLAY, "train", *TINY, "--total-timesteps", total, "--save", "m.zip", cwd=tmp_path)
    one_line(proc, 1, "cannot write m.ckpt/iter-000002.replay.npz (No space left on device): stopped, and saved the model")
    assert "--resume m.ckpt" in proc.stdout
    assert TrainingCheckpoint(tmp_path / "m.ckpt").read()["iteration"] == 1  # the last whole set
    assert R2Zero.load(tmp_path / "m.zip", device="cpu")._iteration == 2  # the model as it was when the write failed
    argv = ["train", *TINY, "--total-timesteps", total, "--save", "m.zip", "--resume", "m.ckpt"]
    resumed = subprocess.run([sys.executable, "-m", "sb3_r2", *argv], cwd=tmp_path, capture_output=True, text=True, timeout=99)
    assert resumed.returncode == 0, resumed.stderr
    assert R2Zero.load(tmp_path / "m.zip", device="cpu").num_timesteps == int(total)
    assert sorted(os.listdir(tmp_path)) == ["m.zip"]


def _no_training(*args, **kwargs):
    raise AssertionError("trained before checking the free space")


@pytest.mark.parametrize("every", ["1", "0"])
def test_train_checks_the_free_space_before_training(tmp_path, monkeypatch, capsys, every):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(R2Zero, "learn", _no_training)
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(disk_space.shutil, "disk_usage", lambda p: usage._replace(free=50_000))
    argv = ["train", *TINY, "--total-timesteps", "9", "--save", "m.zip", "--checkpoint-every", every]
    assert main(argv) == 2
    err = capsys.readouterr().err
    what = "the model and one checkpoint set need" if every == "1" else "the model needs"
    assert err.startswith(f"sb3-r2 train: error: not enough free space in {tmp_path}: 0.0 MiB free, {what}"), err
    assert err.count("\n") == 1 and os.listdir(tmp_path) == []


def test_train_without_checkpoints_keeps_room_for_its_final_save(tmp_path, monkeypatch, capsys):
    """The room is a preallocated file beside --save while training runs, given back just before the save."""
    seen: list[list[str]] = []
    learn = R2Zero.learn

    def spy(self, *args, **kwargs):
        seen.append(sorted(os.listdir(tmp_path)))
        return learn(self, *args, **kwargs)

    monkeypatch.setattr(R2Zero, "learn", spy)
    stale = tmp_path / ".m.zip.reserve.999999999.0badf00d.tmp.reserve"  # left by a kill -9 (no such process)
    stale.write_bytes(b"x")
    argv = ["train", *TINY, "--total-timesteps", "9", "--save", str(tmp_path / "m.zip"), "--checkpoint-every", "0"]
    assert main(argv) == 0
    assert len(seen) == 1 and len(seen[0]) == 1 and seen[0][0].startswith(".m.zip.reserve.")
    reserve = seen[0][0]
    assert int(reserve.split(".")[4]) == os.getpid()
    assert sorted(os.listdir(tmp_path)) == ["m.zip"]  # the reserve given back, the stale one removed


def test_train_without_checkpoints_says_when_the_final_save_finds_no_room(tmp_path, monkeypatch, capsys):
    """Not silently lost: one line saying the model was not written and that nothing else holds the run."""
    import errno

    save = R2Zero.save

    def full(self, path, *args, **kwargs):
        if isinstance(path, (str, os.PathLike)):  # a file, not the size estimate's in-memory copy
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return save(self, path, *args, **kwargs)

    monkeypatch.setattr(R2Zero, "save", full)
    argv = ["train", *TINY, "--total-timesteps", "9", "--save", str(tmp_path / "m.zip"), "--checkpoint-every", "0"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err == (
        f"sb3-r2 train: error: cannot write {tmp_path / 'm.zip'} (No space left on device): the model was not written, "
        "and with no checkpoint this run's training is lost\n"
    )
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------------ a real full disk
def _tmpfs_works() -> bool:
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        return False
    probe = "d=$(mktemp -d) && mount -t tmpfs -o size=64k tmpfs $d && umount $d; rmdir $d"
    try:
        return subprocess.run(["unshare", "-rm", "sh", "-c", probe], capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


tmpfs = pytest.mark.skipif(not _tmpfs_works(), reason="no tmpfs can be mounted here (unshare -rm)")


def _in_tmpfs(tmp_path: Path, size: str, script: str) -> subprocess.CompletedProcess:
    """Run the shell ``script`` in a mount namespace where ``$D`` is an empty tmpfs of ``size`` (gone afterwards:
    the script copies out what the test reads, to ``$OUT``)."""
    d = tmp_path / "tmpfs"
    d.mkdir()
    env = {**os.environ, "D": str(d), "OUT": str(tmp_path), "PY": sys.executable, "PYTHONUNBUFFERED": "1"}
    full = f"mount -t tmpfs -o size={size} tmpfs $D || exit 99\n{script}"
    proc = subprocess.run(["unshare", "-rm", "sh", "-c", full], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode != 99, proc.stderr
    return proc


@tmpfs
def test_solve_into_a_full_tmpfs(tmp_path):
    inst = str(tmp_path / "inst.json")
    assert main(["generate", "--dim", "2", "--n-items", "20", "--count", "30", "--seed", "5", "--out", inst]) == 0
    script = f"""
    $PY -m sb3_r2 solve --method lego --instances {inst} --out $D/o.json --quiet 2> $OUT/err.txt
    echo $? > $OUT/rc.txt
    cp $D/o.partial.jsonl $OUT/kept.jsonl
    ls -a $D > $OUT/ls.txt
    """
    _in_tmpfs(tmp_path, "16k", textwrap.dedent(script))
    err = (tmp_path / "err.txt").read_text().strip()
    assert (tmp_path / "rc.txt").read_text().strip() == "1" and "\n" not in err and "Traceback" not in err, err
    assert "(No space left on device)" in err and "solved instances are kept in" in err, err
    lines = whole_lines(str(tmp_path / "kept.jsonl"))
    assert "format" in lines[0] and 1 <= len(lines) - 1 < 30
    assert (tmp_path / "ls.txt").read_text().split() == [".", "..", "o.partial.jsonl"]  # no lock, no temporary file


@tmpfs
def test_train_refuses_a_tmpfs_without_room_for_a_checkpoint_set(tmp_path):
    script = f"""
    cd $D && $PY -m sb3_r2 train {" ".join(TINY)} --total-timesteps 90 --save m.zip 2> $OUT/err.txt
    echo $? > $OUT/rc.txt
    ls -a $D > $OUT/ls.txt
    """
    _in_tmpfs(tmp_path, "64k", textwrap.dedent(script))
    err = (tmp_path / "err.txt").read_text().strip()
    assert (tmp_path / "rc.txt").read_text().strip() == "2" and "\n" not in err, err
    assert err.startswith("sb3-r2 train: error: not enough free space in") and "one checkpoint set" in err, err
    assert (tmp_path / "ls.txt").read_text().split() == [".", ".."]


@tmpfs
def test_train_without_checkpoints_saves_its_model_after_the_tmpfs_filled_up(tmp_path):
    """The disk fills up while training runs (another writer, once the first iteration is logged): the room kept
    beforehand still takes the model when the 20 s of training are over."""
    script = f"""
    cd $D
    $PY -m sb3_r2 train {" ".join(TINY)} --verbose 1 --total-timesteps 1000000 --time-budget 20 --budget-clock wall \\
        --save m.zip --checkpoint-every 0 > $OUT/out.txt 2> $OUT/err.txt &
    pid=$!
    n=0
    until grep -q total_timesteps $OUT/out.txt || [ $n -ge 1200 ]; do sleep 0.1; n=$((n+1)); done
    cat /dev/zero > fill 2> /dev/null
    kill -0 $pid && echo running > $OUT/filled.txt
    wait $pid
    echo $? > $OUT/rc.txt
    cp m.zip $OUT/ 2> /dev/null
    """
    _in_tmpfs(tmp_path, "2m", textwrap.dedent(script))
    err = (tmp_path / "err.txt").read_text()
    assert (tmp_path / "filled.txt").exists(), err  # the disk was full while the run trained
    assert (tmp_path / "rc.txt").read_text().strip() == "0", err
    model = R2Zero.load(tmp_path / "m.zip", device="cpu")
    assert model.num_timesteps > 0


@pytest.mark.parametrize(
    ("env_id", "kwargs"), [("BinPack2D-v0", {"n_items": 3}), ("BinPack3D-v0", {"n_items": 4}), ("TSP-v0", {"n_cities": 5})]
)
def test_the_size_bounds_hold_for_a_full_replay(env_id, kwargs):
    """:func:`model_bytes_bound` and :func:`replay_bytes_bound`, taken before training, bound the files written
    once ``D`` is full (more games played than it keeps) and Adam has state."""
    import io

    import gymnasium as gym

    env = gym.make(f"sb3_r2:{env_id}", **kwargs)
    model = R2Zero(
        "SetPolicy", env, seed=1, device="cpu", n_simulations=3, episodes_per_iteration=3, gradient_steps=2, batch_size=4,
        replay_games=4, policy_kwargs={"embed_dim": 8, "head_dim": 8},
    )  # fmt: skip
    model_bound, replay_bound = disk_space.model_bytes_bound(model), disk_space.replay_bytes_bound(model)
    model.learn(3 * 3 * next(iter(kwargs.values())))  # 3 iterations of 3 games: 9 games, 4 kept
    assert model.replay_buffer.n_games == 4
    files = io.BytesIO(), io.BytesIO()
    model.save(files[0])
    model.save_replay_buffer(files[1])
    assert files[0].tell() <= model_bound and files[1].tell() <= replay_bound

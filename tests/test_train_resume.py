"""Nothing of an interrupted training run is lost: atomic saves, checkpoints with the replay D, exact resume
(Python API and ``sb3-r2 train``), SIGINT/SIGTERM, output checks before training, pinned torch threads."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_r2 import R2Zero
from sb3_r2.common.checkpoint import MANIFEST_NAME, IterationCheckpoint, TrainingCheckpoint
from sb3_r2.common.files import atomic_path, write_json_atomic
from sb3_r2.experiments.cli import main

TINY = {
    "n_simulations": 3,
    "episodes_per_iteration": 3,
    "n_parallel_games": 2,  # fewer slots than games: a slot starts a new game mid-iteration
    "gradient_steps": 3,
    "batch_size": 4,
    "policy_kwargs": {"embed_dim": 8, "head_dim": 8},
}
N_ITEMS = 3


def make_env(instances: bool = False) -> gym.Env:
    if instances:  # an env cycling through an instance list: its position in the list is state too
        items = [np.array([[1, 2], [2, 2], [3, 1]]), np.array([[2, 3], [1, 1], [3, 3]]), np.array([[1, 1], [2, 1], [1, 3]])]
        return gym.make("sb3_r2:BinPack2D-v0", n_items=N_ITEMS, instances=items)
    return gym.make("sb3_r2:BinPack2D-v0", n_items=N_ITEMS)


def tiny(instances: bool = False) -> R2Zero:
    return R2Zero("SetPolicy", make_env(instances), seed=3, device="cpu", **TINY)


def assert_same_training_state(a: R2Zero, b: R2Zero) -> None:
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert th.equal(sa[k], sb[k]), k
    oa, ob = a.policy.optimizer.state_dict(), b.policy.optimizer.state_dict()
    for k in oa["state"]:
        for name, v in oa["state"][k].items():
            assert th.equal(v, ob["state"][k][name]), (k, name)
    assert (a.num_timesteps, a._iteration, a._episode_num, a._n_updates) == (
        b.num_timesteps,
        b._iteration,
        b._episode_num,
        b._n_updates,
    )
    assert_same_replay(a, b)
    np.testing.assert_array_equal(a.reward_buffer.values, b.reward_buffer.values)
    assert a._rng.bit_generator.state == b._rng.bit_generator.state


def assert_same_replay(a: R2Zero, b: R2Zero) -> None:
    fa, fb = a.replay_buffer.flat(), b.replay_buffer.flat()
    assert len(fa) == len(fb) > 0
    for (x1, m1, p1, z1), (x2, m2, p2, z2) in zip(fa, fb):
        np.testing.assert_array_equal(x1, x2)
        np.testing.assert_array_equal(m1, m2)
        np.testing.assert_array_equal(p1, p2)
        assert z1 == z2


class _Killed(Exception):
    pass


def _crash_in_third_update(monkeypatch) -> None:
    """Make the third iteration's update raise :class:`_Killed`, as a kill would stop the run there."""
    train = R2Zero.train

    def crash(self):
        if self._iteration == 3:
            raise _Killed
        train(self)

    monkeypatch.setattr(R2Zero, "train", crash)


# ---------------------------------------------------------------------------------------------- atomic writes
def test_atomic_path_replaces_whole_or_not_at_all(tmp_path):
    target = tmp_path / "m.zip"
    target.write_bytes(b"old")
    with pytest.raises(_Killed), atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".zip" and tmp != target
        tmp.write_bytes(b"half")
        raise _Killed
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["m.zip"]  # no debris
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["m.zip"]
    write_json_atomic(tmp_path / "r.json", {"a": 1})
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": 1}


def test_a_save_that_fails_midway_keeps_the_previous_model(tmp_path, monkeypatch):
    """The CLI's final save goes through a temporary file: a crash while writing leaves the old model."""
    target = tmp_path / "m.zip"
    tiny().save(target)
    before = target.read_bytes()

    def broken_save(self, path, *a, **k):
        Path(path).write_bytes(b"PK half a zip")
        raise _Killed

    monkeypatch.setattr(R2Zero, "save", broken_save)
    with pytest.raises(_Killed):
        main([*cli_args(tmp_path, 4), "--checkpoint-every", "0"])
    assert target.read_bytes() == before
    assert R2Zero.load(target, device="cpu").num_timesteps == 0


# ---------------------------------------------------------------------------------------------- Python API
@pytest.mark.parametrize(("kill_after", "instances"), [(1, False), (2, False), (2, True)])
def test_learn_resumed_from_a_checkpoint_equals_the_uninterrupted_run(tmp_path, kill_after, instances):
    total = 5 * TINY["episodes_per_iteration"] * N_ITEMS  # 5 iterations
    ref = tiny(instances).learn(total)
    ckpt = TrainingCheckpoint(tmp_path / "ckpt")

    def write_then_die(m):
        ckpt.write(m)
        if m._iteration == kill_after:
            raise _Killed

    with pytest.raises(_Killed):
        tiny(instances).learn(total, callback=IterationCheckpoint(write_then_die))
    # a fresh model object from the files only, as a new process would have
    resumed, record = ckpt.load(R2Zero, make_env(instances), device="cpu")
    assert record["iteration"] == resumed._iteration == kill_after
    assert sorted(p.name for p in ckpt.folder.iterdir()) == sorted(
        ["progress.json", MANIFEST_NAME, record["model"], record["replay"]]
    )
    resumed.learn(total - resumed.num_timesteps, reset_num_timesteps=False)
    assert_same_training_state(ref, resumed)


def test_resume_state_is_plain_json():
    """A safe (pickle-free) loader must be able to read the saved random states."""
    model = tiny()
    assert model._resume_state is None
    model.learn(2 * TINY["episodes_per_iteration"] * N_ITEMS)
    state = model._resume_state
    assert state["iteration"] == 2 and set(state) >= {"rng", "torch", "env"}
    assert json.loads(json.dumps(state)) == state


def test_iteration_checkpoint_every_n_iterations():
    seen = []
    model = tiny()
    model.learn(
        5 * TINY["episodes_per_iteration"] * N_ITEMS, callback=IterationCheckpoint(lambda m: seen.append(m._iteration), 2)
    )
    assert seen == [2, 4]  # after the 5th (last) iteration learn returns: the final save is the caller's
    with pytest.raises(ValueError, match="every"):
        IterationCheckpoint(print, 0)


def test_checkpoint_record_is_checked(tmp_path):
    ckpt = TrainingCheckpoint(tmp_path / "c")
    with pytest.raises(ValueError, match="no training checkpoint"):
        ckpt.read()
    ckpt.folder.mkdir()
    ckpt.progress_path.write_text('{"format": 1, "model": "../../etc/passwd", "replay": "x"}')
    with pytest.raises(ValueError, match="missing"):
        ckpt.read()
    ckpt.progress_path.write_text("{not json")
    with pytest.raises(ValueError, match="not a checkpoint record"):
        ckpt.read()


# ---------------------------------------------------------------------------------------------- torch threads
def test_learn_and_solve_pin_torch_threads():
    before = th.get_num_threads()
    th.set_num_threads(2)
    try:
        model = tiny()
        seen = []
        evaluate = model.policy.evaluate_numpy

        def spy(*a, **k):
            seen.append(th.get_num_threads())
            return evaluate(*a, **k)

        model.policy.evaluate_numpy = spy
        model.learn(TINY["episodes_per_iteration"] * N_ITEMS)
        items = [np.array([[1, 2], [2, 2], [3, 1]]), np.array([[2, 3], [1, 1], [3, 3]])]
        res2 = model.solve(items, n_simulations=4)
        assert seen and set(seen) == {1} and th.get_num_threads() == 2  # pinned inside, restored after
        th.set_num_threads(1)
        res1 = model.solve(items, n_simulations=4)
        assert [r["actions"] for r in res1] == [r["actions"] for r in res2]
        assert [r["reward"] for r in res1] == [r["reward"] for r in res2]
        th.set_num_threads(2)
        seen.clear()
        with pytest.raises(AttributeError):  # the settings are read-only properties of the model's config
            model.n_threads = None
        saved = io.BytesIO()
        model.save(saved)
        saved.seek(0)
        model = R2Zero.load(saved, device="cpu", n_threads=None)  # torch's own setting, as load's keyword
        assert model.n_threads is None and model.config.n_threads is None
        model.policy.evaluate_numpy = spy
        model.solve(items[0], n_simulations=2)
        assert set(seen) == {2}
        with pytest.raises(ValueError, match="n_threads"):
            R2Zero("SetPolicy", make_env(), n_threads=0)
    finally:
        th.set_num_threads(before)


# ---------------------------------------------------------------------------------------------- sb3-r2 train
def cli_args(tmp_path: Path, total: int, save: str = "m.zip") -> list[str]:
    argv = ["train", "--env", "BinPack2D-v0", "--n-items", str(N_ITEMS), "--simulations", "3"]
    argv += ["--episodes-per-iteration", "3", "--n-parallel-games", "2", "--gradient-steps", "3", "--batch-size", "4"]
    argv += ["--embed-dim", "8", "--head-dim", "8", "--seed", "3", "--verbose", "0"]
    return [*argv, "--total-timesteps", str(total), "--save", str(tmp_path / save)]


MOVES_PER_ITERATION = 3 * N_ITEMS


def load_with_replay(model_path: Path, replay_path: Path) -> R2Zero:
    model = R2Zero.load(model_path, env=make_env(), device="cpu")
    model.load_replay_buffer(replay_path)
    return model


def test_cli_checkpoints_and_resumes_exactly_after_a_crash(tmp_path, monkeypatch):
    total = 5 * MOVES_PER_ITERATION
    assert main([*cli_args(tmp_path, total, "ref.zip"), "--save-replay", str(tmp_path / "ref.npz")]) == 0
    assert not (tmp_path / "ref.ckpt").exists()  # a finished run removes its checkpoint
    ref = load_with_replay(tmp_path / "ref.zip", tmp_path / "ref.npz")

    _crash_in_third_update(monkeypatch)
    with pytest.raises(_Killed):
        main(cli_args(tmp_path, total))
    monkeypatch.undo()
    record = TrainingCheckpoint(tmp_path / "m.ckpt").read()
    assert record["iteration"] == 2 and record["num_timesteps"] == 2 * MOVES_PER_ITERATION
    assert record["n_items"] == N_ITEMS and record["wall_s"] > 0
    # a fresh run must not overwrite the checkpoint of the unfinished one
    assert main(cli_args(tmp_path, total)) == 2
    argv = [*cli_args(tmp_path, total), "--resume", str(tmp_path / "m.ckpt"), "--save-replay", str(tmp_path / "m.npz")]
    assert main([*argv, "--checkpoint-every", "0"]) == 0
    assert not (tmp_path / "m.ckpt").exists()  # finished: the checkpoint it resumed from is stale, even unrefreshed
    assert_same_training_state(ref, load_with_replay(tmp_path / "m.zip", tmp_path / "m.npz"))


def test_cli_save_replay_has_a_loading_counterpart(tmp_path):
    total = 4 * MOVES_PER_ITERATION
    assert main([*cli_args(tmp_path, total, "ref.zip"), "--save-replay", str(tmp_path / "ref.npz")]) == 0
    ref = load_with_replay(tmp_path / "ref.zip", tmp_path / "ref.npz")
    # half the run, then its model and D continue to the same total
    assert main([*cli_args(tmp_path, total // 2), "--save-replay", str(tmp_path / "half")]) == 0
    assert (tmp_path / "half.npz").is_file()  # .npz added, as numpy does
    argv = [*cli_args(tmp_path, total), "--resume", str(tmp_path / "m.zip"), "--load-replay", str(tmp_path / "half.npz")]
    assert main([*argv, "--save-replay", str(tmp_path / "m.npz")]) == 0
    assert_same_training_state(ref, load_with_replay(tmp_path / "m.zip", tmp_path / "m.npz"))


def test_cli_sigint_stops_saves_and_restores_the_handlers(tmp_path, monkeypatch, capsys):
    train = R2Zero.train

    def ctrl_c_in_second_update(self):
        train(self)
        if self._iteration == 2:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(R2Zero, "train", ctrl_c_in_second_update)
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert main(cli_args(tmp_path, 100 * MOVES_PER_ITERATION)) == 130
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers
    out = capsys.readouterr().out
    assert "interrupted (SIGINT)" in out and "--resume" in out
    saved = R2Zero.load(tmp_path / "m.zip", device="cpu")
    assert saved._iteration == 2 and 2 * MOVES_PER_ITERATION < saved.num_timesteps < 3 * MOVES_PER_ITERATION
    # the boundary reached before the stop is checkpointed and stays for --resume
    assert TrainingCheckpoint(tmp_path / "m.ckpt").read()["iteration"] == 2


def test_cli_a_second_signal_while_saving_waits_for_the_model(tmp_path, monkeypatch, capsys):
    """Ctrl-C, then Ctrl-C again while the model is written: the model is written whole, the run ends with
    the one-line message and 130, and the handlers are restored."""
    train, save = R2Zero.train, R2Zero.save

    def ctrl_c_in_second_update(self):
        train(self)
        if self._iteration == 2:
            os.kill(os.getpid(), signal.SIGINT)

    def ctrl_c_while_saving(self, path, *args, **kwargs):
        if Path(path).name.startswith(".m.zip."):  # the final model's temporary file, not a checkpoint's
            os.kill(os.getpid(), signal.SIGINT)  # handled at the next bytecode: inside the save
        save(self, path, *args, **kwargs)

    monkeypatch.setattr(R2Zero, "train", ctrl_c_in_second_update)
    monkeypatch.setattr(R2Zero, "save", ctrl_c_while_saving)
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert main(cli_args(tmp_path, 100 * MOVES_PER_ITERATION)) == 130
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers
    out, err = capsys.readouterr()
    assert "interrupted (SIGINT), saving the model" in out and err == ""
    monkeypatch.setattr(R2Zero, "save", save)
    assert R2Zero.load(tmp_path / "m.zip", device="cpu")._iteration == 2


def _wait_for_checkpoint(folder: Path, proc: subprocess.Popen, after: int = 0, timeout: float = 120) -> dict:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        try:
            record = TrainingCheckpoint(folder).read()
            if record["iteration"] > after:
                return record
        except ValueError:
            pass
        time.sleep(0.02)
    proc.kill()
    pytest.fail(f"no checkpoint in {folder} after {timeout} s")


@pytest.fixture
def spawn():
    """Start ``sb3-r2`` subprocesses; any still running when the test ends (a failure) is killed."""
    procs: list[subprocess.Popen] = []

    def start(argv: list[str]) -> subprocess.Popen:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        cmd = [sys.executable, "-m", "sb3_r2", *argv]
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        return procs[-1]

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def test_cli_sigkill_then_sigterm_then_resume_equals_the_uninterrupted_run(tmp_path, spawn):
    endless = cli_args(tmp_path, 10**9)
    proc = spawn(endless)
    killed_at = _wait_for_checkpoint(tmp_path / "m.ckpt", proc)["iteration"]
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    assert not (tmp_path / "m.zip").exists()  # kill -9 saved nothing: only the checkpoint holds the run

    proc = spawn([*endless, "--resume", str(tmp_path / "m.ckpt")])
    _wait_for_checkpoint(tmp_path / "m.ckpt", proc, after=killed_at)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 143, out
    assert "interrupted (SIGTERM)" in out
    assert R2Zero.load(tmp_path / "m.zip", device="cpu").num_timesteps > killed_at * MOVES_PER_ITERATION
    stopped_at = TrainingCheckpoint(tmp_path / "m.ckpt").read()["iteration"]

    total = (stopped_at + 2) * MOVES_PER_ITERATION
    argv = [*cli_args(tmp_path, total), "--resume", str(tmp_path / "m.ckpt"), "--save-replay", str(tmp_path / "m.npz")]
    assert main(argv) == 0
    assert main([*cli_args(tmp_path, total, "ref.zip"), "--save-replay", str(tmp_path / "ref.npz")]) == 0
    ref = load_with_replay(tmp_path / "ref.zip", tmp_path / "ref.npz")
    assert_same_training_state(ref, load_with_replay(tmp_path / "m.zip", tmp_path / "m.npz"))


def test_cli_a_second_sigint_while_the_process_exits_keeps_status_130(tmp_path, spawn):
    """The interpreter takes a moment to shut down after the last line; Python resets its SIGINT handler to the
    default there, and a second Ctrl-C killed the process by the signal (status -2) instead of 130."""
    proc = spawn(cli_args(tmp_path, 10**9))
    _wait_for_checkpoint(tmp_path / "m.ckpt", proc)
    proc.send_signal(signal.SIGINT)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("trained "):
            proc.send_signal(signal.SIGINT)
            break
    out = "".join(lines) + proc.communicate(timeout=60)[0]
    assert proc.returncode == 130, out
    assert "interrupted (SIGINT)" in out and "Traceback" not in out and (tmp_path / "m.zip").is_file()


def _no_training(*args, **kwargs):
    raise AssertionError("trained before checking the output")


@pytest.mark.parametrize(
    ("extra", "setup", "match"),
    [
        ([], lambda p: (p / "m.zip").mkdir(), "is a folder"),
        (["--save", "f/m.zip"], lambda p: (p / "f").write_text(""), "cannot write to"),
        (["--checkpoint-dir", "f"], lambda p: (p / "f").write_text(""), "is a file"),
        (["--save-replay", "d.npz"], lambda p: (p / "d.npz").mkdir(), "is a folder"),
        (["--resume", "missing.ckpt"], lambda p: None, "no such checkpoint folder or model file"),
        (["--load-replay", "d.npz"], lambda p: None, "goes with --resume"),
        (["--resume", "c"], lambda p: (p / "c").mkdir(), "no training checkpoint"),
        # names longer than the file system allows (255 bytes): refused here, not as an OSError traceback
        (["--save", "x" * 300 + ".zip"], lambda p: None, "File name too long"),
        (["--save-replay", "x" * 300 + ".npz"], lambda p: None, "File name too long"),
        (["--checkpoint-dir", "x" * 300], lambda p: None, "File name too long"),
        (["--tensorboard-log", "x" * 300], lambda p: None, "File name too long"),
        (["--tensorboard-log", "f/tb"], lambda p: (p / "f").write_text(""), "cannot write to f/tb"),
        (["--save", ""], lambda p: None, "--save: the path is empty"),
    ],
)
def test_cli_checks_the_output_before_training(tmp_path, monkeypatch, capsys, extra, setup, match):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(R2Zero, "learn", _no_training)
    setup(tmp_path)
    argv = cli_args(Path("."), 100)
    if "--save" in extra:
        argv = argv[:-2]
    assert main([*argv, *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sb3-r2 train: error: ") and match in err and len(err.strip().splitlines()) == 1


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes to read-only folders")
def test_cli_refuses_a_read_only_folder_before_training(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(R2Zero, "learn", _no_training)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main([*cli_args(ro, 100)]) == 2
    finally:
        ro.chmod(0o755)
    assert "cannot write to" in capsys.readouterr().err


def test_checkpoint_write_removes_older_sets_and_debris_of_a_killed_write(tmp_path):
    ckpt = TrainingCheckpoint(tmp_path / "c")
    model = tiny()
    model.learn(TINY["episodes_per_iteration"] * N_ITEMS)
    ckpt.write(model)
    debris = ckpt.folder / ".iter-000001.replay.npz.4242.0badf00d.tmp.npz"  # what kill -9 mid-write leaves
    debris.write_bytes(b"half")
    (ckpt.folder / ".keep").write_text("not ours")
    model.learn(TINY["episodes_per_iteration"] * N_ITEMS, reset_num_timesteps=False)
    record = ckpt.write(model)
    assert sorted(p.name for p in ckpt.folder.iterdir()) == sorted(
        [".keep", "progress.json", MANIFEST_NAME, record["model"], record["replay"]]
    )
    ckpt.remove()
    assert [p.name for p in ckpt.folder.iterdir()] == [".keep"]  # a folder holding other files is kept


def test_cli_refuses_an_unwritable_folder_before_training(tmp_path, monkeypatch, capsys):
    """As the read-only test, also when run as root: a folder where no file can be created."""
    import sb3_r2.common.files as files

    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(R2Zero, "learn", _no_training)
    monkeypatch.setattr(files, "_create_temp", denied)
    assert main(cli_args(tmp_path, 100)) == 2
    err = capsys.readouterr().err
    assert err == f"sb3-r2 train: error: cannot write to {tmp_path}: Permission denied\n"


def test_cli_resumed_time_budget_counts_the_time_already_spent(tmp_path, monkeypatch):
    _crash_in_third_update(monkeypatch)
    with pytest.raises(_Killed):
        main(cli_args(tmp_path, 10**6))
    monkeypatch.undo()
    spent = TrainingCheckpoint(tmp_path / "m.ckpt").read()["wall_s"]
    argv = [*cli_args(tmp_path, 10**6), "--resume", str(tmp_path / "m.ckpt"), "--budget-clock", "wall"]
    assert main([*argv, "--time-budget", str(spent * 0.99)]) == 0
    assert R2Zero.load(tmp_path / "m.zip", device="cpu").num_timesteps == 2 * MOVES_PER_ITERATION + 1  # stopped at once


@pytest.mark.parametrize(
    "state",
    [
        "junk",
        {"rng": {"bit_generator": "os.system", "state": {}}, "torch": ""},
        {"rng": None, "torch": "00"},
        {"iteration": 1, "torch": "zz"},
    ],
)
def test_a_bad_saved_random_state_is_one_clear_error(tmp_path, state):
    model = tiny()
    model._resume_state = state
    model.save(tmp_path / "m.zip")
    loaded = R2Zero.load(tmp_path / "m.zip", env=make_env(), device="cpu")
    with pytest.raises(ValueError, match="saved random states cannot be restored"):
        loaded.learn(10, reset_num_timesteps=False)

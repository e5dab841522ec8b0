"""``sb3-r2 solve`` trusts a partial file only when its header names the run, and two runs never share one ``--out``:
the second is refused at once (one line naming the first), through the lock of :mod:`sb3_r2.common.locking`, which
TSP's ``solve --problem tsp`` holds too."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from sb3_r2.baselines.runner import partial_path
from sb3_r2.common.locking import OutputInUseError, exclusive_lock, lock_path
from sb3_r2.envs import load_solutions
from sb3_r2.envs.tsp import load_tsp_solutions
from sb3_r2.experiments.cli import main


def sb3_r2(*argv: str, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        [sys.executable, "-m", "sb3_r2", *argv], env=env, capture_output=True, text=True, timeout=300, **kwargs
    )


def one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    err = proc.stderr.strip()
    assert proc.returncode == 2 and "\n" not in err and ": error: " in err and "Traceback" not in err, proc.stderr
    for needle in needles:
        assert needle in err, err
    return err


@pytest.fixture
def instances(tmp_path) -> str:
    path = tmp_path / "inst.json"
    assert main(["generate", "--dim", "2", "--n-items", "6", "--count", "4", "--seed", "1", "--out", str(path)]) == 0
    return str(path)


def test_a_partial_file_without_a_header_is_refused(tmp_path, instances):
    """Lines of a random run without their header (the issue's recipe): mcts must not keep them under its name."""
    other = str(tmp_path / "random.json")
    assert sb3_r2("solve", "--method", "random", "--instances", instances, "--out", other, "--quiet").returncode == 0
    lines = [json.dumps(s) for s in json.load(open(other))["solutions"]]
    out = str(tmp_path / "o.json")
    with open(partial_path(out), "w") as f:
        f.write("\n".join(lines) + "\n")
    before = open(partial_path(out)).read()
    proc = sb3_r2("solve", "--method", "mcts", "--simulations", "4", "--instances", instances, "--out", out, "--quiet")
    one_line_error(proc, partial_path(out), "not the header")
    assert not os.path.exists(out) and open(partial_path(out)).read() == before  # nothing kept, nothing lost
    assert not os.path.exists(lock_path(out))


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 120) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        if predicate():
            return
        time.sleep(0.05)
    pytest.fail(f"not reached in {timeout} s")


def test_a_second_solve_on_the_same_out_is_refused_naming_the_first(tmp_path):
    """The first run is slow (mcts, many simulations); while it solves, a second on its --out fails in one line
    that names the first's process id, and the first's partial file and result are untouched by it."""
    inst = str(tmp_path / "big.json")
    assert main(["generate", "--dim", "2", "--n-items", "12", "--count", "40", "--seed", "3", "--out", inst]) == 0
    out = str(tmp_path / "o.json")
    argv = [sys.executable, "-m", "sb3_r2", "solve", "--instances", inst, "--out", out, "--quiet"]
    first = subprocess.Popen(
        [*argv, "--method", "mcts", "--simulations", "3000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        # the lock file names its holder once it is held
        _wait_for(lambda: os.path.exists(lock_path(out)) and f"pid {first.pid}," in open(lock_path(out)).read(), first)
        second = sb3_r2("solve", "--method", "lego", "--instances", inst, "--out", out, "--quiet")
        one_line_error(second, out, "being written by another run", f"pid {first.pid}", "with mcts")
        assert first.poll() is None and os.path.exists(lock_path(out))  # the second did not remove the first's lock
        header = json.loads(open(partial_path(out)).readline())
        assert header["run"]["method"] == "mcts"
    finally:
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=120)
    assert first.returncode == 143, err
    assert not os.path.exists(lock_path(out))  # released and removed on the way out
    # the same second run, once the first is gone, is refused only by the first's header (another method)
    again = sb3_r2("solve", "--method", "lego", "--instances", inst, "--out", out, "--quiet")
    if os.path.exists(partial_path(out)) and open(partial_path(out)).read().count("\n") > 1:
        one_line_error(again, "another run", "method")
    else:  # SIGTERM came before the first solution: nothing to resume, the lego run is free to write
        assert again.returncode == 0 and load_solutions(out)[1] == "lego"


def test_a_lock_left_by_a_killed_run_does_not_block_the_next(tmp_path, instances):
    """flock ends with its process: a lock file left by kill -9 is taken over, then removed."""
    out = str(tmp_path / "o.json")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom sb3_r2.common.locking import exclusive_lock\n"
         f"with exclusive_lock({out!r}, owner='a test'):\n    print('held', flush=True)\n    time.sleep(600)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(OutputInUseError, match=rf"pid {holder.pid}, since .*: a test"):
            with exclusive_lock(out, owner="this test"):
                pass
    finally:
        holder.kill()
        holder.wait()
    assert os.path.exists(lock_path(out))  # kill -9: nobody removed it
    assert main(["solve", "--method", "lego", "--instances", instances, "--out", out, "--quiet"]) == 0
    assert sorted(os.listdir(tmp_path)) == ["inst.json", "o.json"]


@pytest.mark.parametrize("kind", ["symlink", "folder"])
def test_a_lock_path_that_is_not_a_plain_file_is_refused(tmp_path, instances, kind, capsys):
    """A crafted ``OUT.lock`` (a link to a file of the user's) is neither followed nor truncated."""
    out = str(tmp_path / "o.json")
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    if kind == "symlink":
        os.symlink(victim, lock_path(out))
    else:
        os.mkdir(lock_path(out))
    assert main(["solve", "--method", "lego", "--instances", instances, "--out", out, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sb3-r2 solve: error: cannot lock" in err and lock_path(out) in err, err
    assert victim.read_text() == "keep me" and not os.path.exists(out)


def test_a_second_tsp_solve_on_the_same_out_is_refused_naming_the_first(tmp_path):
    """The first run is slow (mcts, many simulations); while it solves, a second TSP run on its --out fails in one
    line naming the first's process id, writes nothing, and leaves the first's lock in place."""
    inst = str(tmp_path / "tsp.json")
    assert main(["generate", "--problem", "tsp", "--n-items", "20", "--count", "40", "--seed", "2", "--out", inst]) == 0
    out = str(tmp_path / "o.json")
    argv = [sys.executable, "-m", "sb3_r2", "solve", "--instances", inst, "--out", out, "--quiet"]
    first = subprocess.Popen(
        [*argv, "--method", "mcts", "--simulations", "3000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        _wait_for(lambda: os.path.exists(lock_path(out)) and f"pid {first.pid}," in open(lock_path(out)).read(), first)
        second = sb3_r2("solve", "--method", "nearest", "--instances", inst, "--out", out, "--quiet")
        err = second.stderr.strip()
        assert second.returncode == 2 and "\n" not in err and "Traceback" not in err, second.stderr
        for needle in ("sb3-r2 solve: error: --out", out, "being written by another run", f"pid {first.pid}", "with mcts"):
            assert needle in err, err
        assert first.poll() is None and os.path.exists(lock_path(out)) and not os.path.exists(out)
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=120)
    # the kernel released the lock with its process: the same second run now writes the file
    again = sb3_r2("solve", "--method", "nearest", "--instances", inst, "--out", out, "--quiet")
    assert again.returncode == 0, again.stderr
    assert load_tsp_solutions(out)[0] == "nearest" and not os.path.exists(lock_path(out))


def test_a_tsp_solve_removes_its_lock_and_refuses_a_lock_that_is_a_link(tmp_path, capsys):
    inst = str(tmp_path / "tsp.json")
    assert main(["generate", "--problem", "tsp", "--n-items", "8", "--count", "2", "--out", inst]) == 0
    out = str(tmp_path / "o.json")
    assert main(["solve", "--method", "nearest", "--instances", inst, "--out", out, "--quiet"]) == 0
    assert sorted(os.listdir(tmp_path)) == ["o.json", "tsp.json"]
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    os.symlink(victim, lock_path(str(tmp_path / "p.json")))
    capsys.readouterr()
    assert main(["solve", "--method", "nearest", "--instances", inst, "--out", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sb3-r2 solve: error: cannot lock" in err, err
    assert victim.read_text() == "keep me" and not os.path.exists(tmp_path / "p.json")

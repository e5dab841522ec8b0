"""``sb3-r2 solve --problem tsp`` holds the lock on ``--out`` that bin packing's ``solve`` holds
(:mod:`sb3_r2.common.locking`): a second TSP run on the same ``--out`` is refused at once, in the same one line naming
the first."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from sb3_r2.common.locking import lock_path
from sb3_r2.envs.tsp import load_tsp_solutions
from sb3_r2.experiments.cli import main


def sb3_r2(*argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run([sys.executable, "-m", "sb3_r2", *argv], env=env, capture_output=True, text=True, timeout=300)


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 120) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        if predicate():
            return
        time.sleep(0.05)
    pytest.fail(f"not reached in {timeout} s")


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

"""A SIGTERM that comes once a command's files are complete (during its final write, after it, or during the
process's exit) does not make the run look failed: ``solve`` (bin packing and TSP) and ``train`` exit 0 with their
files whole, and say so in a line when the signal came during the write (:mod:`sb3_r2.common.interrupts`).

Each case runs ``sb3-r2`` in a subprocess (the command's own process, :func:`~sb3_r2.experiments.cli.console_main`)
whose final write function is wrapped to send the process SIGTERM just before or just after the write."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_r2.baselines.runner import partial_path
from sb3_r2.common.locking import lock_path
from sb3_r2.envs import load_solutions
from sb3_r2.envs.tsp import load_tsp_solutions
from sb3_r2.experiments.cli import main

ROOT = Path(__file__).resolve().parents[1]

#: runs ``sb3-r2 ARGV`` with ``MODULE.NAME`` wrapped to send SIGTERM to its own process ``WHEN`` ("before" or "after")
#: the call; then, as a slow interpreter shutdown would, waits for a line on stdin before it exits
DRIVER = """
import importlib, os, signal, sys
module, name, when = sys.argv[1:4]
del sys.argv[1:4]
mod = importlib.import_module(module)
write = getattr(mod, name)

def wrapped(*args, **kwargs):
    if when == "before":
        os.kill(os.getpid(), signal.SIGTERM)  # handled at the next bytecode: as the write begins
    out = write(*args, **kwargs)
    if when == "after":
        os.kill(os.getpid(), signal.SIGTERM)
    return out

setattr(mod, name, wrapped)
from sb3_r2.experiments.cli import console_main
status = console_main()
print("returned", flush=True)
sys.stdin.readline()
raise SystemExit(status)
"""


def _run(module: str, name: str, when: str, *argv: str, term_at_exit: bool = False) -> subprocess.CompletedProcess:
    """The driver's run; with ``term_at_exit``, a second SIGTERM from outside once the command has returned."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, module, name, when, *argv],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line == "returned\n":
                break
        if term_at_exit and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate("\n", timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, "".join(lines) + out, err)


@pytest.fixture(scope="module")
def instances(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("late") / "inst.json"
    assert main(["generate", "--dim", "2", "--n-items", "6", "--count", "3", "--seed", "1", "--out", str(path)]) == 0
    return str(path)


@pytest.mark.parametrize("when", ["before", "after"])
def test_solve_a_sigterm_during_the_final_write_is_a_complete_run(tmp_path, instances, when):
    out = str(tmp_path / "o.json")
    argv = ["solve", "--method", "lego", "--instances", instances, "--out", out, "--quiet"]
    proc = _run("sb3_r2.baselines.runner", "save_solutions", when, *argv)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == f"sb3-r2 solve: SIGTERM came once the work was done; wrote {out} whole", proc.stderr
    assert "lego: mean reward" in proc.stdout and f"wrote {out}" in proc.stdout
    dim, method, sols = load_solutions(out)
    assert method == "lego" and len(sols) == 3
    assert not os.path.exists(partial_path(out)) and not os.path.exists(lock_path(out))


def test_solve_a_sigterm_while_the_process_exits_keeps_status_0(tmp_path, instances):
    """After the summary line the process only exits; a SIGTERM then used to kill it (status 143, no word)."""
    out = str(tmp_path / "o.json")
    argv = ["solve", "--method", "lego", "--instances", instances, "--out", out, "--quiet"]
    proc = _run("sb3_r2.baselines.runner", "save_solutions", "none", *argv, term_at_exit=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert load_solutions(out)[1] == "lego"


def test_solve_a_sigterm_before_the_last_solution_is_still_an_interruption(tmp_path, instances):
    """The line between the two: a signal while the last instance is kept is an interruption (143), the solutions
    are in the partial file, and --out is not written."""
    out = str(tmp_path / "o.json")
    argv = ["solve", "--method", "lego", "--instances", instances, "--out", out, "--quiet"]
    proc = _run("sb3_r2.baselines.runner", "append_solution", "after", *argv)
    assert proc.returncode == 143, proc.stderr
    kept = f"solved instances are kept in {partial_path(out)}, the same command resumes"
    assert proc.stderr.strip() == f"sb3-r2 solve: interrupted; {kept}", proc.stderr
    assert not os.path.exists(out)


@pytest.mark.parametrize("when", ["before", "after"])
def test_tsp_solve_a_sigterm_during_the_final_write_is_a_complete_run(tmp_path, when):
    inst = str(tmp_path / "tsp.json")
    assert main(["generate", "--problem", "tsp", "--n-items", "8", "--count", "2", "--out", inst]) == 0
    out = str(tmp_path / "o.json")
    argv = ["solve", "--method", "nearest", "--instances", inst, "--out", out, "--quiet"]
    proc = _run("sb3_r2.baselines.tsp.runner", "save_tsp_solutions", when, *argv, term_at_exit=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == f"sb3-r2 solve: SIGTERM came once the work was done; wrote {out} whole", proc.stderr
    assert load_tsp_solutions(out)[0] == "nearest" and not os.path.exists(lock_path(out))


def test_tsp_solve_a_sigterm_while_solving_is_one_line_and_143(tmp_path):
    inst = str(tmp_path / "tsp.json")
    assert main(["generate", "--problem", "tsp", "--n-items", "8", "--count", "2", "--out", inst]) == 0
    out = str(tmp_path / "o.json")
    argv = ["solve", "--method", "nearest", "--instances", inst, "--out", out, "--quiet"]
    proc = _run("sb3_r2.baselines.tsp.runner", "solve_tsp_instance", "before", *argv)
    assert proc.returncode == 143, proc.stderr
    assert proc.stderr.strip() == f"sb3-r2 solve: interrupted; nothing was written to {out}"
    assert not os.path.exists(out) and not os.path.exists(lock_path(out))


TRAIN = ["train", "--env", "BinPack2D-v0", "--n-items", "3", "--simulations", "3", "--episodes-per-iteration", "3"]
TRAIN += ["--n-parallel-games", "2", "--gradient-steps", "3", "--batch-size", "4", "--embed-dim", "8", "--head-dim", "8"]
TRAIN += ["--seed", "3", "--verbose", "0", "--total-timesteps", "18"]


@pytest.mark.parametrize("when", ["before", "after"])
def test_train_a_sigterm_during_the_final_save_is_a_complete_run(tmp_path, when):
    """Training had ended: the model is written whole, the checkpoint removed as after any complete run, exit 0."""
    save = tmp_path / "m.zip"
    proc = _run("sb3_r2.experiments.train", "save_final", when, *TRAIN, "--save", str(save), term_at_exit=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"sb3-r2 train: SIGTERM came once the work was done; wrote {save} whole" in proc.stdout
    assert "interrupted" not in proc.stdout + proc.stderr and "--resume" not in proc.stdout
    from sb3_r2.r2zero import R2Zero

    model = R2Zero.load(save, device="cpu")
    assert model.num_timesteps >= 18 and model._iteration == 2
    assert sorted(os.listdir(tmp_path)) == ["m.zip"]  # the checkpoint is removed


def test_train_a_sigterm_while_it_exits_keeps_status_0(tmp_path):
    save = tmp_path / "m.zip"
    proc = _run("sb3_r2.experiments.train", "save_final", "none", *TRAIN, "--save", str(save), term_at_exit=True)
    assert proc.returncode == 0 and "SIGTERM" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    assert sorted(os.listdir(tmp_path)) == ["m.zip"]

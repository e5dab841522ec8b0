"""Ctrl-C and SIGTERM of ``sb3-r2 solve``: always the documented line and exit status 130 (143 for SIGTERM, which used
to kill it without a word), never a traceback, wherever it lands (also inside a numba-compiled kernel, where a
KeyboardInterrupt used to come out as a SystemError, or a ctypes callback, where it used to be printed and lost)."""

from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sb3_r2.baselines import runner
from sb3_r2.baselines.runner import partial_path
from sb3_r2.experiments import cli
from sb3_r2.experiments.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def instances_3d(tmp_path_factory):
    """3D instances of 30 items: ``ep --starts 16 --beam 16`` spends about half a second on each, in numba kernels."""
    path = tmp_path_factory.mktemp("sigint") / "inst.json"
    assert main(["generate", "--dim", "3", "--n-items", "30", "--count", "8", "--seed", "1", "--out", str(path)]) == 0
    return path


def _spawn_solve(instances: Path, out: Path, *extra: str) -> subprocess.Popen:
    """``sb3-r2 solve`` with ``ep --starts 16 --beam 16`` in a fresh process of its own session (so a signal can go to
    its whole group, as a terminal's Ctrl-C does), its stdout and stderr piped as text."""
    argv = ["solve", "--method", "ep", "--starts", "16", "--beam", "16", "--instances", str(instances), "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen(
        [sys.executable, "-m", "sb3_r2", *argv, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )


def _interrupted_solve(
    instances: Path,
    out: Path,
    delay: float,
    jobs: int,
    sig: int = signal.SIGINT,
    group: bool = True,
    after_one: bool = False,
) -> tuple[int, str]:
    """Run ``solve`` in a fresh process and send ``sig`` ``delay`` seconds after its progress bar appears (the
    solving has begun), or with ``after_one`` after the bar counts a solved instance, to its whole process group as a
    terminal's Ctrl-C does (or to it alone, as ``kill`` does)."""
    proc = _spawn_solve(instances, out, "--jobs", str(jobs))
    try:
        seen = ""
        done = re.compile(r"\b[1-9]\d*/\d+ \[") if after_one else re.compile("inst/s")
        while not done.search(seen):
            c = proc.stderr.read(1)
            if not c:
                break
            seen += c
        time.sleep(delay)
        if group:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, seen + err


def _check_interrupted(rc: int, err: str, out: Path, status: int, what: object) -> None:
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip() and not line.startswith("ep:")]
    assert rc == status, (what, err[-2000:])
    assert "Traceback" not in err and "Error" not in err and "Exception" not in err, (what, err[-2000:])
    part = partial_path(out)
    if os.path.exists(part):  # a partial file holding no solution is removed
        assert lines == [f"sb3-r2 solve: interrupted; solved instances are kept in {part}, the same command resumes"], (
            what,
            err[-2000:],
        )
    else:
        assert lines == ["sb3-r2 solve: interrupted; no instance was solved, nothing was written"], (what, err[-2000:])
    assert not out.exists()


def test_ctrl_c_is_one_line_and_130_wherever_it_lands(tmp_path, instances_3d):
    rng = random.Random(19)
    tries = [(rng.uniform(0.0, 1.5), 1) for _ in range(4)] + [(rng.uniform(0.0, 1.5), 2)]
    for k, (delay, jobs) in enumerate(tries):
        out = tmp_path / f"sol{k}.json"
        rc, err = _interrupted_solve(instances_3d, out, delay, jobs)
        _check_interrupted(rc, err, out, 130, (delay, jobs))


def test_sigterm_is_handled_like_ctrl_c_with_status_143(tmp_path, instances_3d):
    kept = 0
    # the first run waits for a solved instance (its time depends on the machine's load), the others for fixed delays
    runs = [(0.1, 1, False, True), (1.2, 2, True, False), (0.2, 2, False, False)]
    for k, (delay, jobs, group, after_one) in enumerate(runs):
        out = tmp_path / f"sol{k}.json"
        rc, err = _interrupted_solve(instances_3d, out, delay, jobs, signal.SIGTERM, group, after_one)
        _check_interrupted(rc, err, out, 128 + signal.SIGTERM, (delay, jobs, group))
        kept += os.path.exists(partial_path(out))
    assert kept  # the run that waited for a solved instance kept it


def test_a_signal_lost_in_a_ctypes_callback_still_stops_after_the_instance(tmp_path, monkeypatch, capsys):
    """A KeyboardInterrupt raised in a ctypes callback (llvmlite's, while numba compiles) cannot propagate: Python
    printed it ("Exception ignored on calling ctypes callback function") and went on solving every instance."""
    import ctypes

    inst = tmp_path / "inst.json"
    assert main(["generate", "--dim", "2", "--n-items", "5", "--count", "3", "--out", str(inst)]) == 0
    capsys.readouterr()
    calls, real = [], runner._solve_one
    callback = ctypes.CFUNCTYPE(None)(lambda: signal.raise_signal(signal.SIGTERM))

    def solve_one(method, dim, opts, iid, items):
        if not calls:
            callback()  # the handler's KeyboardInterrupt is raised, and dropped, in there
        calls.append(iid)
        return real(method, dim, opts, iid, items)

    monkeypatch.setattr(runner, "_solve_one", solve_one)
    handlers, hook = [signal.getsignal(s) for s in cli.STOP_SIGNALS], sys.unraisablehook
    out = tmp_path / "sol.json"
    assert main(["solve", "--method", "lego", "--instances", str(inst), "--out", str(out), "--quiet"]) == 128 + signal.SIGTERM
    err = capsys.readouterr().err
    part = partial_path(out)
    assert err.strip() == f"sb3-r2 solve: interrupted; solved instances are kept in {part}, the same command resumes"
    assert len(calls) == 1 and len(open(part).read().splitlines()) == 2  # the header and one solution
    assert [signal.getsignal(s) for s in cli.STOP_SIGNALS] == handlers and sys.unraisablehook is hook  # restored


def test_ctrl_c_while_the_sub_commands_load_is_one_line(monkeypatch, capsys):
    """Building the parser imports torch and SB3 (about a second after start): Ctrl-C there was a traceback."""

    def loading():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", loading)
    assert main(["solve", "--help"]) == 130
    assert capsys.readouterr().err == "sb3-r2: interrupted\n"


def test_a_second_ctrl_c_after_the_message_keeps_status_130(tmp_path, instances_3d):
    """Once ``solve`` printed its line, the process only has to exit; a second Ctrl-C there (the interpreter's
    shutdown takes a moment) must not kill it with a traceback and status -2."""
    for k in range(3):
        proc = _spawn_solve(instances_3d, tmp_path / f"o{k}.json")
        try:
            seen = ""
            while "inst/s" not in seen and (c := proc.stderr.read(1)):
                seen += c
            os.killpg(proc.pid, signal.SIGINT)
            while "interrupted;" not in seen and (c := proc.stderr.read(1)):
                seen += c
            os.killpg(proc.pid, signal.SIGINT)
            err = seen + proc.communicate(timeout=60)[1]
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        assert proc.returncode == 130 and "Traceback" not in err, err[-2000:]


@pytest.mark.parametrize("command_process", [False, True])
def test_handlers_after_a_stop_are_restored_in_process_and_ignored_in_the_command(command_process, monkeypatch):
    from sb3_r2.common import interrupts

    monkeypatch.setattr(interrupts, "_command_process", command_process)
    before = {s: signal.getsignal(s) for s in interrupts.STOP_SIGNALS}
    try:
        previous = {s: signal.signal(s, lambda *a: None) for s in interrupts.STOP_SIGNALS}
        interrupts.restore_handlers(previous, stopped=False)
        assert {s: signal.getsignal(s) for s in interrupts.STOP_SIGNALS} == before
        previous = {s: signal.signal(s, lambda *a: None) for s in interrupts.STOP_SIGNALS}
        interrupts.restore_handlers(previous, stopped=True)
        after = {s: signal.getsignal(s) for s in interrupts.STOP_SIGNALS}
        assert after == ({s: signal.SIG_IGN for s in before} if command_process else before)
    finally:
        for s, h in before.items():
            signal.signal(s, h)

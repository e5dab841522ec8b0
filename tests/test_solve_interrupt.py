"""Ctrl-C of ``sb3-r2 solve``: always the documented line and exit status 130, never a traceback, wherever it
lands (also inside a numba-compiled kernel, where a KeyboardInterrupt used to come out as a SystemError)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sb3_r2.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def instances_3d(tmp_path_factory):
    """3D instances of 30 items: ``ep --starts 16 --beam 16`` spends about half a second on each, in numba kernels."""
    path = tmp_path_factory.mktemp("sigint") / "inst.json"
    assert main(["generate", "--dim", "3", "--n-items", "30", "--count", "8", "--seed", "1", "--out", str(path)]) == 0
    return path


def _interrupted_solve(instances: Path, out: Path, delay: float, jobs: int) -> tuple[int, str]:
    """Run ``solve`` in a fresh process and send SIGINT ``delay`` seconds after its progress bar appears (the
    solving has begun), to its whole process group as a terminal's Ctrl-C does."""
    argv = ["solve", "--method", "ep", "--starts", "16", "--beam", "16", "--instances", str(instances), "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "sb3_r2", *argv, "--jobs", str(jobs)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        seen = ""
        while "inst/s" not in seen:
            c = proc.stderr.read(1)
            if not c:
                break
            seen += c
        time.sleep(delay)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, seen + err


def test_ctrl_c_is_one_line_and_130_wherever_it_lands(tmp_path, instances_3d):
    rng = random.Random(19)
    tries = [(rng.uniform(0.0, 1.5), 1) for _ in range(4)] + [(rng.uniform(0.0, 1.5), 2)]
    for k, (delay, jobs) in enumerate(tries):
        out = tmp_path / f"sol{k}.json"
        rc, err = _interrupted_solve(instances_3d, out, delay, jobs)
        lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip() and not line.startswith("ep:")]
        assert rc == 130, (delay, jobs, err[-2000:])
        assert "Traceback" not in err and "Error" not in err, (delay, jobs, err[-2000:])
        assert lines == [
            f"sb3-r2 solve: interrupted; solved instances are kept in {tmp_path / f'sol{k}.partial.jsonl'}, "
            "the same command resumes"
        ], (delay, jobs, err[-2000:])
        assert not out.exists()

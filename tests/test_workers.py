"""Worker processes: ``--jobs`` is capped at the CPU count (one line above it), and the workers of a ``solve``
killed by ``kill -9`` exit with it instead of finishing their instances."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines import runner as runner_module
from sb3_r2.common import workers
from sb3_r2.common.workers import check_jobs, cpu_count
from sb3_r2.envs.instances import InstanceSet, save_instances
from sb3_r2.experiments.cli import main

LINUX = sys.platform.startswith("linux")


def instances_file(path: Path, count: int = 4, n_items: int = 10) -> str:
    from sb3_r2.envs.generator import generate

    rng = np.random.default_rng(0)
    save_instances(path, InstanceSet(2, [generate(2, n_items, 10, rng) for _ in range(count)]))
    return str(path)


def test_cpu_count_is_the_affinity_mask():
    n = cpu_count()
    assert n >= 1
    if hasattr(os, "sched_getaffinity"):
        assert n == len(os.sched_getaffinity(0))


@pytest.mark.parametrize("extra", [1, 1000])
def test_solve_jobs_above_the_cpu_count_is_one_line(tmp_path, extra):
    inst = instances_file(tmp_path / "i.json", count=2, n_items=3)
    jobs = cpu_count() + extra
    r = subprocess.run(
        [sys.executable, "-m", "sb3_r2", "solve", "--method", "random", "--instances", inst, "--out", str(tmp_path / "o.json")]
        + ["--jobs", str(jobs), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and f"--jobs {jobs} is more than the {cpu_count()} CPUs" in r.stderr, r.stderr
    assert not (tmp_path / "o.json").exists()


def test_benchmark_jobs_above_the_cpu_count_is_one_line(tmp_path, capsys):
    jobs = cpu_count() + 1
    assert main(["benchmark", "--out", str(tmp_path / "b"), "--jobs", str(jobs)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--jobs {jobs} is more than the" in err
    assert not (tmp_path / "b").exists()


def test_solve_help_names_the_cap(capsys):
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    assert f"at most the CPU count, {cpu_count()} here" in " ".join(capsys.readouterr().out.split())


def test_check_jobs_accepts_up_to_the_cpu_count(monkeypatch):
    monkeypatch.setattr(workers, "cpu_count", lambda: 3)
    check_jobs(3)
    with pytest.raises(ValueError, match="--jobs 4 is more than the 3 CPUs this process may use: give at most 3"):
        check_jobs(4)


def test_solve_instances_starts_no_more_workers_than_cpus(monkeypatch):
    """A library call asking for more jobs than CPUs gets the CPU count (one here: no pool at all)."""
    import concurrent.futures

    monkeypatch.setattr(runner_module, "cpu_count", lambda: 1)

    def no_pool(*args, **kwargs):
        raise AssertionError("a pool was started")

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", no_pool)
    items = [np.array([[1, 2], [2, 2], [3, 1]]), np.array([[2, 3], [1, 1], [3, 3]])]
    sols = runner_module.solve_instances(InstanceSet(2, items), "random", SolveOptions(), jobs=1000)
    assert len(sols) == 2


def test_exit_with_parent_ends_a_process_whose_parent_is_gone():
    # a pid that is not the process's parent: as if the parent had died before the worker armed the signal
    code = "import os, sys; from sb3_r2.common.workers import exit_with_parent; exit_with_parent({}); print('alive')"
    r = subprocess.run([sys.executable, "-c", code.format("os.getppid() + 1")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "alive" not in r.stdout
    # its real parent: it goes on
    r = subprocess.run([sys.executable, "-c", code.format("os.getppid()")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "alive"


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text(errors="replace")
    except OSError:
        return ""


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_workers_of_a_killed_solve_exit_with_it(tmp_path):
    inst = instances_file(tmp_path / "i.json")
    jobs = min(2, cpu_count())
    if jobs < 2:
        pytest.skip("one CPU: --jobs 2 is refused")
    # 20000 simulations per move: minutes per instance, so a worker still solving would outlive the test
    argv = ["solve", "--method", "mcts", "--simulations", "20000", "--instances", inst, "--out", str(tmp_path / "o.json")]
    proc = subprocess.Popen([sys.executable, "-m", "sb3_r2", *argv, "--jobs", "2", "--quiet"], stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        workers_ = []
        # until both workers are solving (past their imports and warm-up: a few CPU seconds each)
        while time.monotonic() < deadline:
            workers_ = [p for p in _children(proc.pid) if "spawn_main" in _cmdline(p)]
            if len(workers_) == 2 and all(_cpu_s(p) > 8 for p in workers_):
                break
            assert proc.poll() is None, "solve ended before its workers started"
            time.sleep(0.5)
        else:
            pytest.fail(f"the workers did not start in time: {workers_}")
        everyone = _children(proc.pid)  # the workers and multiprocessing's resource tracker
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and any(_alive(p) for p in everyone):
            time.sleep(0.2)
        left = [p for p in everyone if _alive(p)]
        for p in left:
            os.kill(p, signal.SIGKILL)
        assert not left, f"processes outlived their killed parent: {left}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

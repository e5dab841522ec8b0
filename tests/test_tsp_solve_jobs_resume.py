"""``sb3-r2 solve --problem tsp --jobs N`` and the partial-file resume (sb3_r2.baselines.tsp.runner): the same tours
with one and two worker processes, a killed or interrupted run resumes without solving its finished instances again
and ends with the tours of an uninterrupted run, and a partial file of other settings or other instances is refused
in one line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.tsp import runner
from sb3_r2.baselines.tsp.runner import solve_tsp_instances, solve_tsp_to_file, tsp_partial_path, tsp_run_header
from sb3_r2.common.locking import lock_path
from sb3_r2.common.workers import cpu_count
from sb3_r2.envs.instances import InstanceFileError
from sb3_r2.envs.tsp import TSPInstanceSet, generate_coords, load_tsp_solutions, save_tsp_instances
from sb3_r2.experiments.cli import main


def tsp_set(n: int, count: int, seed: int = 3) -> TSPInstanceSet:
    rng = np.random.default_rng(seed)
    return TSPInstanceSet([generate_coords(n, rng) for _ in range(count)], [f"c{k}" for k in range(count)])


def tours(sols) -> dict[str, list[int]]:
    return {s.id: s.tour.tolist() for s in sols}


@pytest.mark.parametrize(
    ("method", "opts"), [("mcts", SolveOptions(simulations=12, seed=5)), ("r2", SolveOptions(simulations=2))]
)
def test_one_and_two_jobs_give_the_same_tours(monkeypatch, method, opts):
    """Two worker processes (forced even on a one-core machine) solve the instances in another order and in other
    processes than one job does; every tour and length is the same, in the instances' order."""
    monkeypatch.setattr(runner, "cpu_count", lambda: 2)
    inst = tsp_set(9, 5)
    seen: list[str] = []
    one = solve_tsp_instances(inst, method, opts, jobs=1)
    two = solve_tsp_instances(inst, method, opts, jobs=2, on_solution=lambda s: seen.append(s.id))
    assert [s.id for s in one] == [s.id for s in two] == inst.ids and sorted(seen) == sorted(inst.ids)
    assert tours(one) == tours(two)
    assert [s.length for s in one] == [s.length for s in two]


def test_the_cli_writes_the_same_file_with_one_and_two_jobs(tmp_path):
    if cpu_count() < 2:
        pytest.skip("--jobs 2 is refused on one core")
    path = str(tmp_path / "i.json")
    save_tsp_instances(path, tsp_set(8, 4))
    files = []
    for jobs in ("1", "2"):
        out = str(tmp_path / f"o{jobs}.json")
        argv = ["solve", "--method", "mcts", "--simulations", "10", "--instances", path, "--out", out, "--jobs", jobs]
        assert main([*argv, "--quiet"]) == 0
        data = json.loads(open(out).read())
        for s in data["solutions"]:
            del s["seconds"]
        files.append(data)
        assert not os.path.exists(tsp_partial_path(out)) and not os.path.exists(lock_path(out))
    assert files[0] == files[1]


def test_a_refused_model_with_two_jobs_is_one_line_and_leaves_nothing(tmp_path, capsys):
    """The model is loaded in this process before any worker starts: its error keeps its message."""
    if cpu_count() < 2:
        pytest.skip("--jobs 2 is refused on one core")
    path = str(tmp_path / "i.json")
    save_tsp_instances(path, tsp_set(8, 3))
    junk = tmp_path / "junk.zip"
    junk.write_text("not a model")
    out = str(tmp_path / "o.json")
    argv = ["solve", "--method", "r2", "--model", str(junk), "--instances", path, "--out", out, "--jobs", "2", "--quiet"]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a readable model zip" in err and "BrokenProcessPool" not in err, err
    assert sorted(os.listdir(tmp_path)) == ["i.json", "junk.zip"]


class Stop(KeyboardInterrupt):
    pass


def _stop_after(k: int):
    """A ``describe`` callback that interrupts the run at its ``k + 1``-th solution (before that one is kept)."""
    calls = []

    def describe(s):
        calls.append(s.id)
        if len(calls) > k:
            raise Stop
        return {"order": len(calls)}

    return describe, calls


def test_an_interrupted_run_resumes_with_only_the_missing_instances(tmp_path, monkeypatch):
    inst = tsp_set(9, 5)
    opts = SolveOptions(simulations=10, seed=1)
    full = str(tmp_path / "full.json")
    whole, kept = solve_tsp_to_file(full, inst, "mcts", opts)
    assert kept == 0 and not os.path.exists(tsp_partial_path(full))

    out = str(tmp_path / "o.json")
    describe, calls = _stop_after(2)
    with pytest.raises(Stop):
        solve_tsp_to_file(out, inst, "mcts", opts, describe=describe)
    part = tsp_partial_path(out)
    assert not os.path.exists(out) and not os.path.exists(lock_path(out))
    lines = open(part).read().splitlines()
    assert json.loads(lines[0])["run"] == json.loads(json.dumps(tsp_run_header("mcts", inst, opts)))
    held = [json.loads(x) for x in lines[1:]]
    assert [h["id"] for h in held] == inst.ids[:2]

    solved: list[str] = []
    real = runner.solve_tsp_instance
    monkeypatch.setattr(runner, "solve_tsp_instance", lambda m, o, iid, c: solved.append(iid) or real(m, o, iid, c))
    sols, kept = solve_tsp_to_file(out, inst, "mcts", opts, describe=lambda s: {"order": 0})
    assert kept == 2 and solved == inst.ids[2:]
    assert tours(sols) == tours(whole) and not os.path.exists(part)
    back = load_tsp_solutions(out)[1]
    assert tours(back) == tours(whole)
    # the kept instances are those of the first run, times and all; the others were solved now
    assert [s.seconds for s in back[:2]] == [h["seconds"] for h in held]
    assert [s.extra["order"] for s in back] == [1, 2, 0, 0, 0]


def test_a_partial_file_of_other_settings_or_other_instances_is_refused(tmp_path):
    inst = tsp_set(9, 4)
    out = str(tmp_path / "o.json")
    describe, _ = _stop_after(1)
    with pytest.raises(Stop):
        solve_tsp_to_file(out, inst, "mcts", SolveOptions(simulations=10), describe=describe)
    part = tsp_partial_path(out)
    before = open(part).read()
    with pytest.raises(InstanceFileError, match="was written by another run.*simulations 10 there, 11 here"):
        solve_tsp_to_file(out, inst, "mcts", SolveOptions(simulations=11))
    with pytest.raises(InstanceFileError, match='method "mcts" there, "2opt" here'):
        solve_tsp_to_file(out, inst, "2opt", SolveOptions())
    assert open(part).read() == before and not os.path.exists(out)  # nothing kept, nothing lost
    other = tsp_set(9, 4, seed=4)  # the same ids, other cities: the kept tour's length is not that instance's
    with pytest.raises(InstanceFileError, match="c0.*does not fit that instance.*remove the file"):
        solve_tsp_to_file(out, other, "mcts", SolveOptions(simulations=10))
    assert open(part).read() == before


def test_r2_runs_are_keyed_by_their_model_files(tmp_path):
    inst = tsp_set(9, 2)
    head = tsp_run_header("r2", inst, SolveOptions())
    assert list(head["model_sha256"]) == ["tsp_20.zip"] and len(head["model_sha256"]["tsp_20.zip"]) == 64
    assert head["options"]["extra"] == {"tsp_starts": 4, "tsp_transforms": 8}
    assert "model_sha256" not in tsp_run_header("2opt", inst, SolveOptions())


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 240) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        if predicate():
            return
        time.sleep(0.05)
    pytest.fail(f"not reached in {timeout} s")


def _solved_lines(part: str) -> int:
    try:
        return max(0, len(open(part).read().splitlines()) - 1)
    except FileNotFoundError:
        return 0


@pytest.mark.parametrize("how", ["kill", "sigterm"])
def test_a_killed_solve_resumes_without_redoing_its_finished_instances(tmp_path, how):
    """``kill -9`` (or SIGTERM: one line, status 143) after two instances; the same command then says it resumes,
    keeps those two as they were and writes the file an uninterrupted run writes."""
    path = str(tmp_path / "i.json")
    save_tsp_instances(path, tsp_set(10, 8))
    out = str(tmp_path / "o.json")
    args = ["solve", "--method", "mcts", "--simulations", "60", "--instances", path]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "sb3_r2", *args, "--out", out]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    part = tsp_partial_path(out)
    try:
        _wait_for(lambda: _solved_lines(part) >= 2, first)
    finally:
        first.send_signal(signal.SIGKILL if how == "kill" else signal.SIGTERM)
        _, err = first.communicate(timeout=120)
    if how == "sigterm":
        assert first.returncode == 143 and err.strip().splitlines()[-1] == (
            f"sb3-r2 solve: interrupted; solved instances are kept in {part}, the same command resumes"
        ), err
    else:
        assert first.returncode == -signal.SIGKILL
    held = {json.loads(x)["id"]: json.loads(x) for x in open(part).read().splitlines()[1:]}
    assert 2 <= len(held) < 8 and not os.path.exists(out)
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"o.json: resuming, {len(held)} of 8 instances already solved" in again.stderr
    assert f"({len(held)} kept from an earlier run)" in again.stdout
    sols = load_tsp_solutions(out)[1]
    for s in sols:
        if s.id in held:  # not solved again: the time measured by the first run
            assert s.seconds == held[s.id]["seconds"] and s.tour.tolist() == held[s.id]["tour"]
    ref = str(tmp_path / "ref.json")
    assert main([*args, "--out", ref, "--quiet"]) == 0
    assert tours(load_tsp_solutions(ref)[1]) == tours(sols)
    assert not os.path.exists(part) and not os.path.exists(lock_path(out))

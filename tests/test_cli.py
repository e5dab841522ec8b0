"""The ``sb3-r2`` command line: generate and solve (lego, random)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sb3_r2.envs import check_packing, load_instances, load_solutions, packing_reward
from sb3_r2.experiments.cli import main


@pytest.fixture
def instances_file(tmp_path):
    path = tmp_path / "inst.json"
    assert main(["generate", "--dim", "2", "--n-items", "6", "--count", "4", "--seed", "3", "--out", str(path)]) == 0
    return path


def test_generate_is_seeded(tmp_path, instances_file):
    other = tmp_path / "again.json"
    main(["generate", "--dim", "2", "--n-items", "6", "--count", "4", "--seed", "3", "--out", str(other)])
    assert json.loads(other.read_text()) == json.loads(instances_file.read_text())
    assert len(load_instances(other)) == 4


@pytest.mark.parametrize("method", ["lego", "random"])
def test_solve_writes_feasible_solutions(tmp_path, instances_file, method, capsys):
    out = tmp_path / "sol.json"
    assert main(["solve", "--method", method, "--instances", str(instances_file), "--out", str(out), "--quiet"]) == 0
    assert "mean reward" in capsys.readouterr().out
    inst = load_instances(instances_file)
    dim, solver, sols = load_solutions(out)
    assert (dim, solver) == (2, method) and [s.id for s in sols] == inst.ids
    for items, s in zip(inst.items, sols):
        assert check_packing(items, s.positions, s.sizes) == []
        assert s.reward == pytest.approx(packing_reward(items, s.positions, s.sizes))
        assert s.seconds >= 0


def test_bad_input_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "sb3-r2/instances@1", "dim": 2, "instances": [{"id": "z", "items": [[1, -1]]}]}')
    assert main(["solve", "--method", "lego", "--instances", str(bad), "--out", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "instance 'z'" in err and "non-positive" in err and "Traceback" not in err


def test_generate_rejects_too_many_items(tmp_path, capsys):
    assert main(["generate", "--dim", "2", "--n-items", "101", "--side", "10", "--out", str(tmp_path / "x.json")]) == 2
    assert "--n-items" in capsys.readouterr().err


def test_python_dash_m(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sb3_r2", "--help"], capture_output=True, text=True, check=True)
    assert "generate" in out.stdout and "solve" in out.stdout


def test_lego_matches_the_papers_reading():
    """Mean Lego reward on generated sets; the reference reading gave about 0.85 (2D-10) and 0.78 (3D-10)."""
    from sb3_r2.baselines import SolveOptions, get_method
    from sb3_r2.envs import generate

    lego = get_method("lego")
    for dim, lo, hi in ((2, 0.82, 0.89), (3, 0.72, 0.81)):
        rewards = []
        for seed in range(60):
            items = generate(dim, 10, 10, seed)
            r = lego(items, dim, SolveOptions())
            rewards.append(packing_reward(items, r.positions, r.sizes))
        assert lo < np.mean(rewards) < hi


def test_jobs_give_the_same_packings(tmp_path, instances_file):
    """``--jobs 2`` solves in worker processes; the packings (mcts: seeded per instance) are those of one process."""
    sols = {}
    for jobs in (1, 2):
        out = tmp_path / f"mcts{jobs}.json"
        argv = ["solve", "--method", "mcts", "--simulations", "8", "--instances", str(instances_file), "--out", str(out)]
        assert main([*argv, "--quiet", "--jobs", str(jobs)]) == 0
        sols[jobs] = load_solutions(out)[2]
    assert [s.id for s in sols[2]] == load_instances(instances_file).ids
    for a, b in zip(sols[1], sols[2]):
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.sizes, b.sizes) and a.reward == b.reward


def test_first_instance_is_not_timed_with_the_set_up(monkeypatch, instances_file):
    """A process's one-off set-up (loading a model, compiling kernels) is paid by an untimed warm-up solve."""
    import time

    from sb3_r2.baselines import runner
    from sb3_r2.baselines.lego import solve as lego

    calls = []

    def slow_first(items, dim, opts):
        if not calls:
            time.sleep(0.5)
        calls.append(len(items))
        return lego(items, dim, opts)

    monkeypatch.setattr(runner, "get_method", lambda name: slow_first)
    sols = runner.solve_instances(load_instances(instances_file), "lego", runner.SolveOptions())
    assert calls[0] == 2 and calls[1:] == [6] * 4  # the two-item warm-up, then the instances
    assert max(s.seconds for s in sols) < 0.25


def _interrupt_after(monkeypatch, k: int) -> list[str]:
    """Make ``_solve_one`` raise KeyboardInterrupt (a Ctrl-C) once ``k`` instances are solved."""
    from sb3_r2.baselines import runner

    solve_one, calls = runner._solve_one, []

    def interrupted(method, dim, opts, iid, items):
        if len(calls) == k:
            raise KeyboardInterrupt
        calls.append(iid)
        return solve_one(method, dim, opts, iid, items)

    monkeypatch.setattr(runner, "_solve_one", interrupted)
    return calls


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_interrupted_solve_resumes(tmp_path, instances_file, monkeypatch, capsys, jobs):
    """Ctrl-C keeps the solved instances; the same command solves only the others and writes the packings of an
    uninterrupted run (mcts is seeded per instance), then removes the partial file."""
    from sb3_r2.baselines import runner

    argv = ["solve", "--method", "mcts", "--simulations", "6", "--instances", str(instances_file)]
    assert main([*argv, "--out", str(tmp_path / "whole.json"), "--quiet"]) == 0
    whole = load_solutions(tmp_path / "whole.json")[2]
    out, partial = tmp_path / "r.json", tmp_path / "r.partial.jsonl"
    with monkeypatch.context() as m:
        calls = _interrupt_after(m, 2)
        assert main([*argv, "--out", str(out)]) == 130  # jobs 1 here: the patch does not reach worker processes
    assert "kept in" in capsys.readouterr().err and not out.exists()
    assert len(partial.read_text().splitlines()) == 3  # the header and two solutions
    solved, real = [], runner.solve_instances

    def spy(inst, *a, **k):
        solved.extend(inst.ids)
        return real(inst, *a, **k)

    monkeypatch.setattr(runner, "solve_instances", spy)
    assert main([*argv, "--out", str(out), "--jobs", str(jobs)]) == 0
    captured = capsys.readouterr()
    assert "resuming, 2 of 4 instances already solved" in captured.err and "(2 kept from an earlier run)" in captured.out
    assert calls == [s.id for s in whole[:2]] and solved == [s.id for s in whole[2:]] and not partial.exists()
    resumed = load_solutions(out)[2]
    assert [s.id for s in resumed] == [s.id for s in whole]
    for a, b in zip(resumed, whole):
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.sizes, b.sizes) and a.reward == b.reward


def test_resume_refuses_other_settings_and_other_instances(tmp_path, instances_file, monkeypatch, capsys):
    """A partial file is resumed only by the run that wrote it: other options, or a packing that does not fit
    the instance of that id (another instances file), are one-line errors that leave the file as it is."""
    argv = ["solve", "--method", "mcts", "--simulations", "6", "--out", str(tmp_path / "r.json")]
    with monkeypatch.context() as m:
        _interrupt_after(m, 2)
        assert main([*argv, "--instances", str(instances_file)]) == 130
    partial = tmp_path / "r.partial.jsonl"
    before = partial.read_text()
    capsys.readouterr()
    assert main([*argv, "--instances", str(instances_file), "--seed", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "another run (options.seed 0 there, 1 here)" in err
    other = tmp_path / "other.json"  # the same ids, other items
    gen = ["generate", "--dim", "2", "--n-items", "6", "--count", "4", "--seed", "3", "--side", "9"]
    assert main([*gen, "--out", str(other)]) == 0
    assert load_instances(other).ids == load_instances(instances_file).ids
    capsys.readouterr()
    assert main([*argv, "--instances", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "does not fit that instance" in err and partial.read_text() == before

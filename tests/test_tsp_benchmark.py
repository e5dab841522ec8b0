"""``sb3-r2 benchmark --problem tsp`` (sb3_r2.experiments.tsp_benchmark): a tiny run end to end, its resume, OR-Tools
at R2's time, the head-to-head counts, and one-line errors for methods of the other problem."""

from __future__ import annotations

import csv
import math
import os

import numpy as np
import pytest

from sb3_r2.envs.tsp import load_tsp_instances, load_tsp_solutions, tour_length
from sb3_r2.experiments.cli import main
from sb3_r2.experiments.tsp_benchmark import write_tsp_head_to_head

pytest.importorskip("ortools")


def test_a_tiny_tsp_benchmark_end_to_end_and_resume(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["benchmark", "--problem", "tsp", "--out", str(out), "--sizes", "8", "--count", "3"]
    assert main([*argv, "--methods", "nearest", "2opt", "r2", "ortools", "--simulations", "2"]) == 0
    table = capsys.readouterr().out
    for m in ("nearest", "2opt", "r2", "ortools"):
        assert f"| TSP-8 | {m} | 3 |" in table
    assert "| TSP-8 |" in (out / "tsp_head_to_head.md").read_text()
    # the instances of sb3-r2 generate --problem tsp --n-items 8 --count 3 --seed 0
    gen = tmp_path / "gen.json"
    assert main(["generate", "--problem", "tsp", "--n-items", "8", "--count", "3", "--out", str(gen)]) == 0
    inst, want = load_tsp_instances(out / "instances" / "tsp_8.json"), load_tsp_instances(gen)
    assert inst.ids == want.ids and all(np.array_equal(a, b) for a, b in zip(inst.coords, want.coords))
    rows = list(csv.DictReader(open(out / "tsp_results.csv")))
    assert [r["method"] for r in rows[::3]] == ["nearest", "2opt", "r2", "ortools"] and len(rows) == 12
    coords = dict(zip(inst.ids, inst.coords))
    tours = {
        (m, s.id): s
        for m in ("nearest", "2opt", "r2", "ortools")
        for s in load_tsp_solutions(out / "solutions" / f"tsp_8_{m}.json")[1]
    }
    for r in rows:  # the lengths are the tours', the gaps to the shortest tour of that instance
        s = tours[(r["method"], r["instance"])]
        assert math.isclose(float(r["length"]), tour_length(coords[r["instance"]], s.tour), rel_tol=1e-12)
        best = min(tours[(m, r["instance"])].length for m in ("nearest", "2opt", "r2", "ortools"))
        assert math.isclose(float(r["gap_to_best"]), float(r["length"]) / best - 1, abs_tol=1e-12)
    # match-r2 (the default): OR-Tools got R2's mean seconds per instance on the cell (at least 0.1 s)
    r2_mean = np.mean([tours[("r2", i)].seconds for i in inst.ids])
    assert all(tours[("ortools", i)].extra["time_limit"] == max(r2_mean, 0.1) for i in inst.ids)
    # a finished cell is not recomputed; a run in pieces ends with one table of every finished cell
    path = out / "solutions" / "tsp_8_2opt.json"
    before = os.stat(path).st_mtime_ns
    assert main([*argv, "--methods", "insertion", "2opt", "--simulations", "2"]) == 0
    assert os.stat(path).st_mtime_ns == before
    rows = list(csv.DictReader(open(out / "tsp_results.csv")))
    assert [r["method"] for r in rows[::3]] == ["nearest", "insertion", "2opt", "r2", "ortools"]
    assert not [f for f in os.listdir(out / "solutions") if "partial" in f or f.endswith(".lock")]
    # another --count or other settings on the same folder are refused in one line
    capsys.readouterr()
    assert main([*argv[:-1], "4", "--methods", "nearest", "--simulations", "2"]) == 2
    assert main([*argv, "--methods", "nearest", "--simulations", "3"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "holds 3 instances, not --count 4" in err[0] and "simulations=2" in err[1], err


def test_methods_of_the_other_problem_are_refused_in_one_line(tmp_path, capsys):
    for argv, needle in (
        (["--problem", "tsp", "--methods", "lego"], "--methods lego is not a TSP method"),
        (["--methods", "2opt"], "--methods 2opt is not a bin-packing method (a TSP one: add --problem tsp)"),
        (["--problem", "tsp", "--generator", "uniform"], "--generator applies to bin packing only, not --problem tsp"),
        (["--problem", "tsp", "--dims", "2"], "--dims applies to bin packing only"),
    ):
        capsys.readouterr()
        assert main(["benchmark", "--out", str(tmp_path / "b"), "--count", "1", "--sizes", "5", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err
        assert not os.path.exists(tmp_path / "b")  # refused before anything is written


def test_tsp_head_to_head_counts_shorter_tours_as_wins(tmp_path):
    def row(method, instance, length):
        return {"n_cities": 20, "method": method, "instance": instance, "length": length}

    rows = [row("r2", "a", 3.0), row("r2", "b", 4.0), row("r2", "c", 5.0)]
    rows += [row("2opt", "a", 3.5), row("2opt", "b", 4.0 * (1 + 1e-12)), row("2opt", "c", 4.9)]
    rows += [row("nearest", "a", 2.0)]  # only one instance in common
    table = write_tsp_head_to_head(str(tmp_path), rows)
    assert "| TSP-20 | 1/1/1 | 0/0/1 |" in table and table == (tmp_path / "tsp_head_to_head.md").read_text()
    assert write_tsp_head_to_head(str(tmp_path), [row("2opt", "a", 3.0)]) == ""

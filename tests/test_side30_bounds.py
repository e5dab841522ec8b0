"""benchmarks/side30.py's lower bounds on uniform instances: the bound file, the report's ``C*/C_lb`` and gap table, the
per-instance columns, and the stop on a packing cheaper than its bound."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from sb3_r2.baselines.cost_bounds import combinatorial_bound
from sb3_r2.envs.costs import ideal_cost, packing_cost, total_volume
from sb3_r2.envs.instances import InstanceSet, Solution, load_instances, load_solutions

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "side30.py"
spec = importlib.util.spec_from_file_location("side30_bounds", SCRIPT)
side30 = importlib.util.module_from_spec(spec)
spec.loader.exec_module(side30)


@pytest.mark.parametrize("bound_time", ["0", "0.05"])
def test_uniform_run_bounds_every_instance_and_reports_the_gap(tmp_path, bound_time):
    out = tmp_path / "u"
    argv = ["--out", str(out), "--count", "3", "--cells", "2d-6", "--methods", "lego", "ep-16x16", "--quiet"]
    assert side30.main([*argv, "--generator", "uniform", "--bound-time", bound_time]) == 0
    inst = load_instances(out / "instances" / "2d_6.json")
    bounds = json.loads((out / "bounds" / "2d_6.json").read_text())
    assert bounds["settings"] == {"time_limit": float(bound_time), "support": True}
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    lego = {s.id: s for s in load_solutions(out / "solutions" / "2d_6_lego.json")[2]}
    for items, iid in zip(inst.items, inst.ids):
        lb = bounds["instances"][iid]["bound"]
        assert combinatorial_bound(items) <= lb <= packing_cost(lego[iid].positions, lego[iid].sizes)
        for r in (r for r in rows if r["instance"] == iid):
            assert float(r["lower_bound"]) == lb
            assert float(r["reward_bound"]) == pytest.approx(ideal_cost(total_volume(items), 2) / lb)
    text = (out / "side30.md").read_text()
    ub = np.mean([float(r["reward_bound"]) for r in rows if r["method"] == "lego"])
    gap = np.mean([1 - float(r["reward"]) / float(r["reward_bound"]) for r in rows if r["method"] == "lego"])
    assert f"| `C*/C_lb` | {ub:.3f} (± " in text and "3 instances" in text and f"| lego | {gap:.3f} (± " in text
    refuted = sum(b["bins_refuted"] for b in bounds["instances"].values())
    with_any = sum(b["bins_refuted"] > 0 for b in bounds["instances"].values())
    assert f"| bins CP-SAT refuted | {refuted} on {with_any} instances |" in text
    if bound_time == "0":
        assert refuted == 0  # no CP-SAT time: the combinatorial bound alone


def test_cut_instances_get_no_bound_unless_asked(tmp_path):
    out = tmp_path / "c"
    assert side30.main(["--out", str(out), "--count", "2", "--cells", "2d-4", "--methods", "lego", "--quiet"]) == 0
    assert not (out / "bounds").exists() and "C*/C_lb" not in (out / "side30.md").read_text()


def test_a_packing_below_its_bound_stops_the_run():
    items = np.array([[3, 3]] * 3)  # bound 12 (a stack), though the area allows 11
    inst = InstanceSet(2, [items], ["a"])
    # overlapping, in a 6x5 bin of cost 11: what a broken method might return
    cheat = Solution("a", np.array([[0, 0], [3, 0], [0, 2]]), np.array([[3, 3]] * 3), 0.9, 1.0)
    assert packing_cost(cheat.positions, cheat.sizes) == 11
    rows = [{"dim": 2, "n_items": 3, "method": "bad", "instance": "a", "reward": 0.9, "seconds": 1.0}]
    with pytest.raises(RuntimeError, match="below its proved bound"):
        side30.add_bounds(rows, inst, {"a": {"bound": 12}}, {"bad": {"a": cheat}})


def test_a_cpsat_bound_joins_where_higher():
    items = np.array([[3, 3]] * 3)
    inst = InstanceSet(2, [items], ["a"])
    sol = Solution("a", np.array([[0, 0], [0, 3], [0, 6]]), np.array([[3, 3]] * 3), 0.9, 1.0, {"bound": 11.6})
    rows = [{"dim": 2, "n_items": 3, "method": "cpsat", "instance": "a", "reward": 0.9, "seconds": 1.0}]
    side30.add_bounds(rows, inst, {"a": {"bound": 11}}, {"cpsat": {"a": sol}})
    assert rows[0]["lower_bound"] == 12  # CP-SAT's 11.6 on an integer cost is 12


@pytest.mark.parametrize("bad", ["-1", "inf", "nan"])
def test_a_bad_bound_time_is_one_line(tmp_path, capsys, bad):
    with pytest.raises(SystemExit) as e:
        side30.main(["--out", str(tmp_path / "b"), "--cells", "2d-4", "--generator", "uniform", "--bound-time", bad])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and "--bound-time must be a number >= 0" in err[-1] and not (tmp_path / "b").exists()

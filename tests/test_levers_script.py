"""benchmarks/levers.py at a tiny size: one arm trains, snapshots and is evaluated, a finished run is skipped, and the
table compares each arm with the baseline at the same CPU."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "levers.py"
spec = importlib.util.spec_from_file_location("levers_script", SCRIPT)
levers = importlib.util.module_from_spec(spec)
spec.loader.exec_module(levers)

TINY = ["--dim", "2", "--n-items", "3", "--side", "4", "--budget-min", "0.02", "--snapshot-min", "0.01", "--val-count", "3"]


def test_one_arm_trains_snapshots_evaluates_and_is_not_run_twice(tmp_path):
    out = tmp_path / "runs"
    assert levers.main(["--out-dir", str(out), "--arm", "mirror", *TINY]) == 0
    record = json.loads((out / "mirror-seed0" / "train.json").read_text())
    ev = json.loads((out / "mirror-seed0" / "eval.json").read_text())
    assert record["done"] and record["levers"] == {"mirror_augment": True} and record["n_simulations"] == 32
    assert record["snapshots"][0]["cpu_s"] == 0 and record["snapshots"][-1]["path"] == "final.zip"
    assert set(ev["r2_net"]) == {s["path"] for s in record["snapshots"]}
    assert all(0 < r <= 1 for r in ev["r2_net"].values())
    # a finished run is returned as recorded (a new run would have another wall time)
    assert levers.train_run(out / "mirror-seed0", levers.run_settings(_args(out), "mirror", 0)) == record


def _args(out: Path):
    import argparse

    return argparse.Namespace(dim=2, n_items=3, side=4, budget_min=0.02, snapshot_min=0.01, out_dir=out)


def _fake_run(out: Path, arm: str, values: dict[str, float], cpu: list[float], seed: int = 0) -> None:
    folder = out / f"{arm}-seed{seed}"
    folder.mkdir(parents=True)
    snaps = [{"iteration": k, "cpu_s": c, "games": 50 * k, "path": p} for k, (p, c) in enumerate(zip(values, cpu))]
    record = {"done": True, "levers": levers.ARMS[arm], "iterations": 3, "games": 150, "spent_s": 120.0, "wall_s": 300.0}
    (folder / "train.json").write_text(json.dumps({**record, "snapshots": snaps}))
    (folder / "eval.json").write_text(json.dumps({"settings": {}, "r2_net": values}))


def test_report_compares_each_arm_with_the_baseline_of_its_seed_at_the_same_cpu(tmp_path):
    out, res = tmp_path / "runs", tmp_path / "res"
    _fake_run(out, "baseline", {"a.zip": 0.5, "b.zip": 0.6, "final.zip": 0.7}, [0, 60, 120])
    _fake_run(out, "expert", {"a.zip": 0.5, "b.zip": 0.65, "final.zip": 0.68}, [0, 60, 120])
    _fake_run(out, "baseline", {"a.zip": 0.4, "b.zip": 0.45, "final.zip": 0.5}, [0, 60, 120], seed=1)
    _fake_run(out, "expert", {"a.zip": 0.4, "b.zip": 0.55, "final.zip": 0.51}, [0, 60, 120], seed=1)
    argv = ["--out-dir", str(out), "--report", "--arms", "baseline", "expert", "--seeds", "0", "1", "--budget-min", "2"]
    argv += ["--report-at", "1", "2"]
    assert levers.main([*argv, "--results-dir", str(res)]) == 0
    text = (res / "levers.md").read_text()
    assert "| expert | " in text and "0.6500 (+0.050)" in text and "0.6800 (-0.020)" in text
    assert "0.5500 (+0.100)" in text and "0.5100 (+0.010)" in text  # seed 1 against seed 1's baseline
    assert "| 75.0 |" in text  # 150 games in 2 CPU minutes


@pytest.mark.parametrize("bad", [["--budget-min", "0"], ["--jobs", "0"]])
def test_bad_numbers_are_one_line_and_status_2(tmp_path, capsys, bad):
    assert levers.main(["--out-dir", str(tmp_path), *bad]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1

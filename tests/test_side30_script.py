"""benchmarks/side30.py at a tiny size: the report's layout, r2's head-to-head, resuming per (cell, method)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "side30.py"
spec = importlib.util.spec_from_file_location("side30", SCRIPT)
side30 = importlib.util.module_from_spec(spec)
spec.loader.exec_module(side30)


def test_side30_tiny_run_reports_and_resumes(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s30"
    argv = ["--out", str(out), "--count", "2", "--cells", "2d-4", "3d-3", "--methods", "lego", "ep-16x16", "--quiet"]
    assert side30.main(argv) == 0
    text = (out / "side30.md").read_text()
    assert "### 3D, side 30 (total volume 27,000)" in text and "### 2D, side 30 (total area 900)" in text
    assert "| ep-16x16 | " in text and " s |" in text and "instances per cell: 2 (of --count 2)" in text
    # a finished (cell, method) is never solved again
    monkeypatch.setattr(side30, "solve_to_file", lambda *a, **k: pytest.fail("a finished cell was solved again"))
    assert side30.main(argv) == 0
    # the equal-time methods need r2's time on the cell first: one line
    with pytest.raises(SystemExit, match="needs r2's time"):
        side30.main(["--out", str(out), "--count", "2", "--cells", "2d-4", "--methods", "ep-time", "--quiet"])


def test_report_counts_r2s_wins_per_instance():
    rows = [
        {"dim": 3, "n_items": 20, "method": m, "instance": i, "reward": r, "seconds": 1.0}
        for m, i, r in [("r2", "a", 0.9), ("r2", "b", 0.8), ("lego", "a", 0.5), ("lego", "b", 0.8)]
    ]
    text = side30.report(rows, 2)
    assert "| lego | 1/1/0 |" in text and "| r2 | 0.850 (± 0.050) · 0% · 1.00 s |" in text


def test_stored_rows_join_the_report_renamed_where_played_again(tmp_path):
    rows = [
        {"dim": 2, "n_items": 20, "method": "r2", "instance": i, "reward": r, "seconds": 1.0}
        for i, r in [("a", 0.99), ("b", 0.9)]
    ]
    stored = tmp_path / "results.csv"
    stored.write_text(
        "dim,n_items,method,instance,reward,seconds\n"
        "2,20,r2,a,0.98,0.5\n2,20,r2,b,0.95,0.5\n2,20,rectpack,a,0.99,2.0\n2,20,rectpack,b,0.9,2.0\n"
        "2,20,rectpack,z,0.1,2.0\n2,30,rectpack,a,0.1,2.0\n"  # another instance, another cell: left out
    )
    got = side30.stored_rows(str(stored), rows)
    assert sorted((r["method"], r["instance"]) for r in got) == [
        ("r2@stored", "a"), ("r2@stored", "b"), ("rectpack", "a"), ("rectpack", "b")
    ]
    text = side30.report(rows + got, 2)
    assert "| rectpack | 0/2/0 |" in text and "| r2@stored | 1/0/1 |" in text
    assert "| r2@stored | 0.965 (± 0.015) · 0% · 0.50 s |" in text

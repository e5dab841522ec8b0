"""``sb3-r2 demo``: its table printed once, header first, rows in order, and the same table in ``results.md``."""

from __future__ import annotations

from sb3_r2.experiments.cli import main


def test_demo_prints_the_table_once_in_order(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--count", "2", "--timesteps", "10", "--simulations", "2", "--time-limit", "0.2", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out.splitlines()
    rows = [line for line in printed if line.startswith("|")]
    assert rows[0] == "| method | mean reward (± std) | optimal % | seconds / instance |" and rows[1] == "|---|---|---|---|"
    assert sum(line.startswith("| method |") for line in printed) == 1
    labels = [row.split(" | ")[0][2:] for row in rows[2:]]
    assert len(labels) == len(set(labels)) >= 5 and labels[:3] == ["random", "lego", "ep (16 starts, beam 16)"]
    header = printed.index(rows[0]) - 2
    assert printed[header].startswith("2 instances of 2D with 10 items (seed 0)")
    assert (out / "results.md").read_text().splitlines() == [printed[header], "", *rows]
    assert (out / "r2zero.zip").is_file() and printed[-1] == f"wrote {out / 'results.md'}"

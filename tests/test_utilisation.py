"""Volume utilisation (items' area/volume over the minimal bin's), recomputed from the placements: 1.0 on a perfect
packing, below it with a gap, 0 for a solver's fallback packing, and reported by ``solve`` and the benchmark tables."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import SolveOptions, utilisation
from sb3_r2.baselines.lego import solve as lego
from sb3_r2.envs import Solution, generate, load_solutions
from sb3_r2.envs.generator import generate_uniform
from sb3_r2.envs.geometry import packing_utilisation
from sb3_r2.envs.verify import check_packing
from sb3_r2.experiments.benchmark import collect_rows, write_tables
from sb3_r2.experiments.cli import main

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "side30.py"


@pytest.mark.parametrize("dim, side, n, seed", [(2, 10, 1, 0), (2, 30, 20, 1), (3, 10, 10, 2), (3, 30, 50, 3)])
def test_a_perfect_packing_uses_the_whole_bin(dim, side, n, seed):
    items, positions, sizes = generate(dim, n, side, seed, return_solution=True)
    assert check_packing(items, positions, sizes, support=False) == []  # the pieces where they were cut: no overlap
    assert packing_utilisation(positions, sizes) == 1.0


def test_utilisation_is_the_items_volume_over_the_bins():
    # two 2x2 squares side by side in a 4x2 bin, then one lifted onto a 2x4 column: the same volume, other bins
    assert packing_utilisation([[0, 0], [2, 0]], [[2, 2], [2, 2]]) == 1.0
    assert packing_utilisation([[0, 0], [3, 0]], [[2, 2], [2, 2]]) == 8 / 10  # a gap of 1 x 2
    assert packing_utilisation([[0, 0, 0], [0, 0, 1]], [[1, 2, 1], [3, 1, 1]]) == 5 / (3 * 2 * 2)
    with pytest.raises(ValueError, match="no items"):
        packing_utilisation(np.zeros((0, 2)), np.zeros((0, 2)))


@settings(max_examples=40, deadline=None)
@given(dim=st.sampled_from([2, 3]), n=st.integers(1, 12), seed=st.integers(0, 10_000))
def test_utilisation_of_a_real_packing_is_recomputed_from_its_placements(dim, n, seed):
    items = generate_uniform(dim, n, 1, 9, seed)
    res = lego(items, dim, SolveOptions())
    assert check_packing(items, res.positions, res.sizes) == []
    sol = Solution("a", res.positions, res.sizes, reward=0.5, seconds=0.0)
    far = (res.positions + res.sizes).max(axis=0)
    expected = sum(math.prod(map(int, it)) for it in items) / math.prod(map(int, far))
    assert 0 < utilisation(sol) <= 1 and utilisation(sol) == pytest.approx(expected, rel=1e-12)
    # a solver's fallback (no feasible packing in time) scores 0, as its reward does
    assert utilisation(Solution("a", res.positions, res.sizes, 0.5, 0.0, {"feasible": False})) == 0.0


def test_solve_prints_utilisation_next_to_the_reward(tmp_path, capsys):
    inst, out = tmp_path / "i.json", tmp_path / "s.json"
    flags = ["--generator", "uniform", "--edge-min", "2", "--edge-max", "6", "--count", "3"]
    assert main(["generate", "--dim", "2", "--n-items", "6", *flags, "--out", str(inst)]) == 0
    capsys.readouterr()
    assert main(["solve", "--method", "lego", "--instances", str(inst), "--out", str(out), "--quiet"]) == 0
    line = capsys.readouterr().out.strip()
    used = np.mean([utilisation(s) for s in load_solutions(out)[2]])
    assert line.startswith("lego: mean reward ") and f", utilisation {used:.4f} (± " in line, line


def test_benchmark_tables_report_utilisation(tmp_path):
    folder = tmp_path / "solutions"
    folder.mkdir()
    inst, out = tmp_path / "i.json", folder / "2d_4_lego.json"
    assert main(["generate", "--dim", "2", "--n-items", "4", "--side", "4", "--count", "2", "--out", str(inst)]) == 0
    assert main(["solve", "--method", "lego", "--instances", str(inst), "--out", str(out), "--quiet"]) == 0
    rows = collect_rows(str(tmp_path))
    assert [r["utilisation"] for r in rows] == [utilisation(s) for s in load_solutions(out)[2]]
    table = write_tables(str(tmp_path), rows)
    mean = np.mean([r["utilisation"] for r in rows])
    assert "| mean reward (± std) | utilisation (± std) |" in table and f"| {mean:.3f} (± " in table


def test_side30_report_has_a_utilisation_table(tmp_path):
    spec = importlib.util.spec_from_file_location("side30", SCRIPT)
    side30 = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(side30)
    out = tmp_path / "u"
    argv = ["--out", str(out), "--count", "2", "--cells", "2d-5", "--methods", "lego", "--quiet", "--generator", "uniform"]
    assert side30.main(argv) == 0
    text = (out / "side30.md").read_text()
    used = np.mean([utilisation(s) for s in load_solutions(out / "solutions" / "2d_5_lego.json")[2]])
    assert "### 2D, uniform item edges in [2, 15] (no perfect packing known)" in text
    assert "mean volume utilisation (± std)" in text and f"| lego | {used:.3f} (± " in text
    with pytest.raises(SystemExit) as e:
        side30.main(["--out", str(tmp_path / "v"), "--cells", "2d-5", "--generator", "uniform", "--edge-min", "0"])
    assert e.value.code == 2 and not (tmp_path / "v").exists()

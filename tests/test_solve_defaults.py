"""The methods' defaults for settings left unset (:func:`sb3_r2.baselines.method_defaults`): ``--method r2`` on bin
packing mixes roll-outs (guillotine in 2D, ep in 3D) at ``lambda = 0.5`` with 64 simulations in 3D and 128 in 2D;
everything else keeps the paper's 300."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sb3_r2.baselines import (
    GUMBEL_DEFAULT_SIMULATIONS,
    MIXED_DEFAULT_SIMULATIONS,
    PAPER_SIMULATIONS,
    R2_DEFAULT_ROLLOUT_MIX,
    SolveOptions,
    method_defaults,
)
from sb3_r2.baselines.search_methods import solve_r2
from sb3_r2.baselines.tsp import R2_TSP_ROLLOUT_MIX, R2_TSP_SIMULATIONS
from sb3_r2.envs.generator import generate
from sb3_r2.experiments.cli import main


@pytest.mark.parametrize(
    "method, problem, dim, given, mix, sims",
    [
        ("r2", "binpack", 3, {}, R2_DEFAULT_ROLLOUT_MIX, 56),  # polished, at fewer simulations
        ("r2", "binpack", 3, {"polish_iters": 0}, R2_DEFAULT_ROLLOUT_MIX, 64),
        ("r2", "binpack", 2, {}, R2_DEFAULT_ROLLOUT_MIX, 128),
        ("r2-cpsat", "binpack", 3, {}, R2_DEFAULT_ROLLOUT_MIX, 56),
        ("r2", "binpack", 2, {"rollout_mix": 0.0}, 0.0, PAPER_SIMULATIONS),
        ("r2", "binpack", 3, {"rollout_mix": 0.0, "search": "gumbel"}, 0.0, GUMBEL_DEFAULT_SIMULATIONS),
        ("r2", "binpack", 3, {"simulations": 300}, R2_DEFAULT_ROLLOUT_MIX, 300),
        ("r2", "binpack", 2, {"rollout_mix": 0.25, "simulations": 8}, 0.25, 8),
        ("r2", "tsp", 2, {}, R2_TSP_ROLLOUT_MIX, R2_TSP_SIMULATIONS),
        ("r2", "tsp", 2, {"search": "gumbel", "rollout_mix": 0.5}, 0.5, R2_TSP_SIMULATIONS),
        ("r2", "tsp", 2, {"simulations": 100}, R2_TSP_ROLLOUT_MIX, 100),
        ("mcts", "tsp", 2, {}, None, PAPER_SIMULATIONS),
        ("mcts", "binpack", 2, {}, None, PAPER_SIMULATIONS),
        ("ep", "binpack", 3, {}, None, PAPER_SIMULATIONS),
    ],
)
def test_unset_settings_take_the_method_default(method, problem, dim, given, mix, sims):
    opts = method_defaults(method, SolveOptions(**given), problem, dim=dim)
    assert opts.rollout_mix == mix and opts.simulations == sims
    assert method_defaults(method, opts, problem, dim=dim) is opts  # nothing left to fill: the same object
    assert MIXED_DEFAULT_SIMULATIONS == {2: 128, 3: 64}


def test_default_r2_is_the_mixed_search():
    """``solve_r2`` with nothing set plays exactly the explicit ``lambda = 0.5``, 56-simulation search polished by
    1000 rounds in 3D."""
    items = generate(3, 8, 10, np.random.default_rng(3))
    default = solve_r2(items, 3, SolveOptions())
    explicit = solve_r2(items, 3, SolveOptions(rollout_mix=0.5, simulations=56, polish_iters=1000))
    paper = solve_r2(items, 3, SolveOptions(rollout_mix=0.0, simulations=64, polish_iters=0))
    assert default.extra["simulations"] == 56 and "polished" in default.extra
    assert np.array_equal(default.positions, explicit.positions) and np.array_equal(default.sizes, explicit.sizes)
    assert default.extra == explicit.extra
    # the roll-outs change the search: its answer may come from one of them, never the plain search's
    assert paper.extra.get("source") != "rollout"


def test_solutions_file_header_names_the_defaults_and_resumes_explicitly(tmp_path, monkeypatch):
    """A default 2D run's partial file names ``rollout_mix`` 0.5 and 128 simulations, so the same run spelled out
    resumes it (and a run of the paper's search is refused)."""
    from sb3_r2.baselines import runner
    from sb3_r2.envs import InstanceFileError, load_instances, load_solutions

    inst, out = tmp_path / "inst.json", tmp_path / "sol.json"
    assert main(["generate", "--dim", "2", "--n-items", "5", "--count", "2", "--seed", "1", "--out", str(inst)]) == 0
    sets, real = load_instances(inst), runner._solve_one

    def first_only(method, dim, opts, iid, items):
        if iid != sets.ids[0]:
            raise KeyboardInterrupt
        return real(method, dim, opts, iid, items)

    monkeypatch.setattr(runner, "_solve_one", first_only)
    with pytest.raises(KeyboardInterrupt):
        runner.solve_to_file(out, sets, "r2", SolveOptions())
    header = json.loads(open(runner.partial_path(out)).readline())
    assert header["run"]["options"]["rollout_mix"] == R2_DEFAULT_ROLLOUT_MIX
    assert header["run"]["options"]["simulations"] == MIXED_DEFAULT_SIMULATIONS[2]
    monkeypatch.setattr(runner, "_solve_one", real)
    with pytest.raises(InstanceFileError):
        runner.solve_to_file(out, sets, "r2", SolveOptions(rollout_mix=0.0))
    _, kept = runner.solve_to_file(out, sets, "r2", SolveOptions(rollout_mix=0.5, simulations=128))
    assert kept == 1 and len(load_solutions(out)[2]) == 2

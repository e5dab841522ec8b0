"""The settings of the search at inference (sb3_r2/search/options.py): one function decides every default, the
solve runner resolves them once per solve, and ``R2Zero.solve(options=...)`` searches as ``sb3-r2 solve`` does."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sb3_r2.baselines as baselines
from sb3_r2.baselines import ResolvedOptions, SolveOptions, method_defaults, search_methods, search_options
from sb3_r2.baselines import runner as solve_runner
from sb3_r2.envs.generator import generate
from sb3_r2.envs.instances import InstanceSet
from sb3_r2.search.options import (
    GUMBEL_DEFAULT_SIMULATIONS,
    MIXED_DEFAULT_SIMULATIONS,
    PAPER_SIMULATIONS,
    POLISHED_DEFAULT_SIMULATIONS,
    R2_DEFAULT_POLISH_ITERS,
    R2_DEFAULT_ROLLOUT,
    R2_DEFAULT_ROLLOUT_MIX,
    R2_TSP_ROLLOUT_MIX,
    R2_TSP_SEARCH,
    R2_TSP_SIMULATIONS,
    ROLLOUTS,
    R2SearchOptions,
    resolve_search_options,
)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_bin_packing_defaults(dim):
    polished = R2_DEFAULT_POLISH_ITERS[dim] > 0
    assert resolve_search_options("binpack", dim) == R2SearchOptions(
        n_simulations=POLISHED_DEFAULT_SIMULATIONS[dim] if polished else MIXED_DEFAULT_SIMULATIONS[dim],
        incumbent=True,
        rollout_mix=R2_DEFAULT_ROLLOUT_MIX,
        rollout=R2_DEFAULT_ROLLOUT[dim],
        polish_iters=R2_DEFAULT_POLISH_ITERS[dim],
    )
    assert (R2_DEFAULT_POLISH_ITERS[2], R2_DEFAULT_POLISH_ITERS[3]) == (0, 1000)
    assert resolve_search_options("binpack", dim, rollout_mix=0).n_simulations == PAPER_SIMULATIONS
    assert resolve_search_options("binpack", dim, rollout_mix=0, search="gumbel").n_simulations == GUMBEL_DEFAULT_SIMULATIONS
    assert resolve_search_options("binpack", dim, rollout_mix=0).rollout is None


def test_the_tsp_defaults():
    r = resolve_search_options("tsp")
    assert (r.n_simulations, r.search, r.rollout_mix, r.rollout, r.incumbent) == (
        R2_TSP_SIMULATIONS,
        R2_TSP_SEARCH,
        R2_TSP_ROLLOUT_MIX,
        None,
        True,
    )


@settings(max_examples=60, deadline=None)
@given(
    problem=st.sampled_from(["binpack", "tsp"]),
    dim=st.sampled_from([2, 3]),
    sims=st.none() | st.integers(1, 500),
    search=st.none() | st.sampled_from(["puct", "gumbel"]),
    m=st.none() | st.integers(1, 32),
    incumbent=st.none() | st.booleans(),
    mix=st.none() | st.floats(0, 1),
    rollout=st.none() | st.sampled_from(["ep", "ep-contact", "portfolio"]),
)
def test_given_settings_are_kept_and_every_default_is_decided(problem, dim, sims, search, m, incumbent, mix, rollout):
    r = resolve_search_options(
        problem,
        dim,
        n_simulations=sims,
        search=search,
        max_considered_actions=m,
        incumbent=incumbent,
        rollout_mix=mix,
        rollout=rollout,
    )
    assert r.n_simulations == (sims if sims is not None else r.n_simulations) and r.n_simulations >= 1
    assert r.search == (search if search is not None or problem == "binpack" else R2_TSP_SEARCH)
    assert r.max_considered_actions == m
    assert r.incumbent is (incumbent is not False)
    assert r.rollout_mix == (mix if mix is not None else r.rollout_mix) and 0 <= r.rollout_mix <= 1
    if rollout is not None:
        assert r.rollout == rollout
    elif problem == "binpack" and r.rollout_mix:
        assert r.rollout in ROLLOUTS
    # resolving the resolved settings changes nothing: the decision is made once
    assert resolve_search_options(problem, dim, **_given(r)) == r


def _given(r: R2SearchOptions) -> dict:
    d = asdict(r)
    return {"n_simulations": d.pop("n_simulations"), **d}


@pytest.mark.parametrize(("rollout", "dim", "message"), [("guillotine", 3, "packs 2D instances only"), ("x", 2, "unknown")])
def test_a_bad_roll_out_is_refused_in_one_line(rollout, dim, message):
    with pytest.raises(ValueError, match=message):
        resolve_search_options("binpack", dim, rollout=rollout)
    with pytest.raises(ValueError, match=message):
        method_defaults("r2", SolveOptions(rollout=rollout), dim=dim)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"rollout_mix": 0.0},
        {"rollout_mix": 0.3, "simulations": 9},
        {"search": "gumbel", "rollout_mix": 0.0},
        {"rollout": "ep"},
    ],
)
def test_the_header_records_what_the_search_uses(dim, kwargs):
    """``method_defaults`` (the header's values) and ``search_options`` (the search's) agree."""
    opts = method_defaults("r2", SolveOptions(**kwargs), dim=dim)
    r2 = search_options(opts, "binpack", dim)
    assert isinstance(opts, ResolvedOptions)
    assert (opts.simulations, opts.rollout_mix, opts.rollout) == (r2.n_simulations, r2.rollout_mix, r2.rollout)
    assert method_defaults("r2", opts, dim=dim) is opts


def test_a_solve_decides_its_defaults_once(tmp_path, monkeypatch):
    calls: list[type] = []
    real = baselines.method_defaults

    def counting(method, opts, *args, **kwargs):
        if not isinstance(opts, ResolvedOptions):
            calls.append(type(opts))
        return real(method, opts, *args, **kwargs)

    for module in (solve_runner, search_methods):
        monkeypatch.setattr(module, "method_defaults", counting)
    rng = np.random.default_rng(0)
    instances = InstanceSet(2, [generate(2, 4, 10, rng) for _ in range(2)], ["a", "b"])
    opts = SolveOptions(rollout_mix=0.0, simulations=3)
    sols, _ = solve_runner.solve_to_file(tmp_path / "s.json", instances, "r2", opts)
    assert len(sols) == 2
    assert calls == [SolveOptions]


def test_r2zero_solve_with_the_resolved_options_packs_as_the_command_line_method():
    from sb3_r2.baselines.polish import IncumbentPolish
    from sb3_r2.baselines.rollouts import make_rollout
    from sb3_r2.r2zero.inference import load_model

    items = generate(3, 5, 10, np.random.default_rng(5))
    opts = resolve_search_options("binpack", 3, n_simulations=8)
    model = load_model(None, 3, n_items=5, side=10)
    assert opts.polish_iters > 0  # the 3D default polishes: the same polish object, seeded by the solve's seed (0)
    direct = model.solve(
        items, options=opts, rollout=make_rollout(opts.rollout, 3), polish=IncumbentPolish(opts.polish_iters, seed=0)
    )
    method = search_methods.solve_r2(items, 3, SolveOptions(simulations=8))
    assert np.array_equal(direct["positions"], method.positions) and np.array_equal(direct["sizes"], method.sizes)
    one_by_one = model.solve(
        items,
        n_simulations=8,
        rollout_mix=opts.rollout_mix,
        rollout=make_rollout(opts.rollout, 3),
        incumbent=True,
        polish=IncumbentPolish(opts.polish_iters, seed=0),
    )
    assert np.array_equal(one_by_one["positions"], direct["positions"])
    with pytest.raises(ValueError, match="either as options= or one by one"):
        model.solve(items, options=opts, n_simulations=8)

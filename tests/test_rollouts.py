"""The roll-out policies of ``--method r2`` (:mod:`sb3_r2.baselines.rollouts`): every one completes reachable env states
to feasible packings scored as the env scores them, the guillotine completion recovers guillotine tilings given in
cut order, the portfolio is never worse than its best member, and the solve default is what a solutions file records."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import R2_DEFAULT_ROLLOUT, ROLLOUTS, ROLLOUTS_2D, SolveOptions, method_defaults
from sb3_r2.baselines.guillotine_rollout import guillotine_complete
from sb3_r2.baselines.rollouts import PORTFOLIO, ROLLOUT_FACTORIES, PortfolioRollout, make_rollout
from sb3_r2.envs import check_packing, packing_reward
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import from_internal
from sb3_r2.experiments.cli import main


def _episode_states(items, dim, rng, support):
    """Every state of one random legal episode of the env (the leaves a search meets)."""
    env = BinPackEnv.sized_for(dim, len(items), support=support)
    env.reset(options={"items": items})
    out = []
    for _ in range(len(items)):
        out.append(env.get_state())
        env.step(int(rng.integers(env.action_masks().sum())))
    return out


def test_the_registry_names_every_rollout():
    assert set(ROLLOUT_FACTORIES) == set(ROLLOUTS) and set(ROLLOUTS_2D) < set(ROLLOUTS)
    for dim, names in PORTFOLIO.items():
        assert all(n in ROLLOUTS and (dim == 2 or n not in ROLLOUTS_2D) for n in names)
    for name in ROLLOUTS:
        assert make_rollout(name, 2).name == name
        if name not in ROLLOUTS_2D:
            assert make_rollout(name, 3).name == name


@settings(max_examples=40, deadline=None)
@given(
    dim=st.integers(2, 3),
    n=st.integers(1, 16),
    side=st.integers(3, 12),
    seed=st.integers(0, 10_000),
    support=st.booleans(),
    name=st.sampled_from(ROLLOUTS),
)
def test_every_rollout_completes_reachable_states_feasibly(dim, n, side, seed, support, name):
    if dim == 3 and name in ROLLOUTS_2D:
        name = "ep"
    items = generate(dim, min(n, side**dim), side, seed)
    states = _episode_states(items, dim, np.random.default_rng(seed), support)
    rollout = make_rollout(name, dim, support=support)
    final = rollout(states, np.full(len(states), 0.25))
    for st_, f in zip(states, final):
        reward, p, s = rollout.complete_state(st_)
        assert check_packing(items, p, s, support=support) == []
        assert reward == pytest.approx(packing_reward(items, p, s), abs=1e-12) and f == pytest.approx(0.25 + reward)
        placed = np.flatnonzero(st_.placed)
        # the leaf's placements are kept
        assert p[placed].tolist() == from_internal(st_.pos, dim)[placed].tolist()
        assert s[placed].tolist() == from_internal(st_.size, dim)[placed].tolist()
    assert rollout.best_for(states[0].inst)[0] == pytest.approx(final.max() - 0.25)
    assert rollout.n_rollouts == len(states)


@pytest.mark.parametrize("name", ROLLOUTS)
@pytest.mark.parametrize("support", [True, False])
def test_rollouts_are_feasible_at_side_30(name, support):
    dims = (2,) if name in ROLLOUTS_2D else (2, 3)
    for dim in dims:
        rng = np.random.default_rng(dim + 10 * support)
        items = generate(dim, 30, 30, rng)
        rollout = make_rollout(name, dim, support=support)
        for st_ in _episode_states(items, dim, rng, support)[::4]:
            reward, p, s = rollout.complete_state(st_)
            assert check_packing(items, p, s, support=support) == [] and 0 < reward <= 1


def _peel_tiling(side: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A square of ``side`` cut by guillotine cuts that each peel one item off the rest's bottom or left side (the
    last item is the rest): the items in cut order (each listed in a random orientation), their corners and sizes."""
    x0, y0, pos, size = 0, 0, [], []
    for _ in range(n - 1):
        w, h = side - x0, side - y0
        if max(w, h) < 2:
            break
        bottom = h >= 2 and (w < 2 or rng.random() < 0.5)
        cut = int(rng.integers(1, (h if bottom else w)))
        pos.append((x0, y0))
        size.append((w, cut) if bottom else (cut, h))
        if bottom:
            y0 += cut
        else:
            x0 += cut
    pos.append((x0, y0))
    size.append((side - x0, side - y0))
    size_a = np.array(size, np.int64)
    flip = rng.random(len(size_a)) < 0.5
    items = np.where(flip[:, None], size_a[:, ::-1], size_a)
    return items, np.array(pos, np.int64), size_a


@pytest.mark.parametrize(("fit", "split"), [("baf", "minas"), ("bssf", "slas")])
@pytest.mark.parametrize("support", [True, False])
@pytest.mark.parametrize("seed", range(12))
def test_guillotine_recovers_a_guillotine_tiling_given_in_cut_order(fit, split, support, seed):
    rng = np.random.default_rng(seed)
    side = int(rng.integers(5, 40))
    items, pos, size = _peel_tiling(side, int(rng.integers(2, 25)), rng)
    assert check_packing(items, pos, size) == [] and packing_reward(items, pos, size) == 1.0  # a tiling of the square
    empty = np.zeros(0, np.int64)
    zero = np.zeros_like(items)
    p, s = guillotine_complete(items, zero, zero, empty, support=support, fit=fit, split=split, order=np.arange(len(items)))
    assert check_packing(items, p, s, support=support) == []
    assert packing_reward(items, p, s) == 1.0  # the square again: a perfect packing
    # from a prefix of the tiling too: its first items where they were cut
    k = len(items) // 2
    p, s = guillotine_complete(
        items, pos, size, np.arange(k), support=support, fit=fit, split=split, order=np.arange(k, len(items))
    )
    assert packing_reward(items, p, s) == 1.0 and p[:k].tolist() == pos[:k].tolist()


def test_guillotine_refuses_bad_input():
    items = generate(2, 4, 5, 0)
    zero, empty = np.zeros_like(items), np.zeros(0, np.int64)
    with pytest.raises(ValueError, match="packs 2D items"):
        guillotine_complete(generate(3, 4, 5, 0), np.zeros((4, 3)), np.zeros((4, 3)), empty)
    with pytest.raises(ValueError, match="unknown guillotine rule 'bl'"):
        guillotine_complete(items, zero, zero, empty, fit="bl")
    with pytest.raises(ValueError, match="order must list every unplaced item once"):
        guillotine_complete(items, zero, zero, empty, order=np.array([0, 1, 1, 2]))


@settings(max_examples=30, deadline=None)
@given(dim=st.integers(2, 3), n=st.integers(2, 16), seed=st.integers(0, 10_000), support=st.booleans())
def test_the_portfolio_is_never_worse_than_its_best_member(dim, n, seed, support):
    items = generate(dim, n, 10, seed)
    members = [make_rollout(m, dim, support=support) for m in PORTFOLIO[dim]]
    portfolio = PortfolioRollout(members)
    for st_ in _episode_states(items, dim, np.random.default_rng(seed), support):
        got = portfolio.complete_state(st_)[0]
        best = max(m.complete_state(st_)[0] for m in members)
        assert got == best


def test_the_portfolio_refuses_mixed_members():
    with pytest.raises(ValueError, match="at least one member"):
        PortfolioRollout([])
    with pytest.raises(ValueError, match="share their dimension and support rule"):
        PortfolioRollout([make_rollout("ep", 2), make_rollout("ep", 3)])


@pytest.mark.parametrize("dim", [2, 3])
def test_the_default_rollout_is_what_the_solutions_header_records(tmp_path, monkeypatch, dim):
    from sb3_r2.baselines import runner
    from sb3_r2.envs import InstanceFileError, load_instances

    assert method_defaults("r2", SolveOptions(), dim=dim).rollout == R2_DEFAULT_ROLLOUT[dim]
    assert method_defaults("r2", SolveOptions(rollout_mix=0.0), dim=dim).rollout is None
    inst, out = tmp_path / "inst.json", tmp_path / "sol.json"
    assert main(["generate", "--dim", str(dim), "--n-items", "4", "--count", "2", "--seed", "1", "--out", str(inst)]) == 0
    sets, real = load_instances(inst), runner._solve_one

    def first_only(method, d, opts, iid, items):
        if iid != sets.ids[0]:
            raise KeyboardInterrupt
        return real(method, d, opts, iid, items)

    monkeypatch.setattr(runner, "_solve_one", first_only)
    with pytest.raises(KeyboardInterrupt):
        runner.solve_to_file(out, sets, "r2", SolveOptions(simulations=2))
    header = json.loads(open(runner.partial_path(out)).readline())
    assert header["run"]["options"]["rollout"] == R2_DEFAULT_ROLLOUT[dim]
    monkeypatch.setattr(runner, "_solve_one", real)
    other = next(r for r in ROLLOUTS if r != R2_DEFAULT_ROLLOUT[dim] and r not in ROLLOUTS_2D)
    with pytest.raises(InstanceFileError):
        runner.solve_to_file(out, sets, "r2", SolveOptions(simulations=2, rollout=other))
    _, kept = runner.solve_to_file(out, sets, "r2", SolveOptions(simulations=2, rollout=R2_DEFAULT_ROLLOUT[dim]))
    assert kept == 1


@pytest.mark.parametrize("name", ["ep-contact", "guillotine", "portfolio"])
def test_cli_rollout_writes_checked_solutions(tmp_path, name):
    from sb3_r2.envs import load_instances, load_solutions

    inst, out = tmp_path / "inst.json", tmp_path / "sol.json"
    assert main(["generate", "--dim", "2", "--n-items", "6", "--count", "2", "--seed", "3", "--out", str(inst)]) == 0
    flags = ["--simulations", "4", "--rollout", name]
    assert main(["solve", "--method", "r2", "--instances", str(inst), "--out", str(out), "--quiet", *flags]) == 0
    run, _, sols = load_solutions(out)
    for items, s in zip(load_instances(inst).items, sols):
        assert check_packing(items, s.positions, s.sizes) == []
        assert s.reward == pytest.approx(packing_reward(items, s.positions, s.sizes), abs=1e-12)


@pytest.mark.parametrize(
    ("dim", "flags", "needle"),
    [
        (3, ["--rollout", "guillotine"], "the roll-out policy 'guillotine' packs 2D instances only"),
        (2, ["--rollout", "ep", "--rollout-mix", "0"], "--rollout needs roll-outs mixed into the leaf values"),
    ],
)
def test_cli_refuses_rollouts_that_cannot_run(tmp_path, one_line_error, dim, flags, needle):
    inst, out = tmp_path / "inst.json", tmp_path / "sol.json"
    assert main(["generate", "--dim", str(dim), "--n-items", "4", "--count", "1", "--seed", "1", "--out", str(inst)]) == 0
    assert main(["solve", "--method", "r2", "--instances", str(inst), "--out", str(out), "--quiet", *flags]) == 2
    one_line_error(needle)
    assert not out.exists()


def test_cli_refuses_rollout_for_other_methods(tmp_path, instances_file, one_line_error):
    out = tmp_path / "sol.json"
    assert main(["solve", "--method", "ep", "--rollout", "ep", "--instances", str(instances_file), "--out", str(out)]) == 2
    one_line_error("--rollout applies to --method r2 only")

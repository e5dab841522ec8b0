"""Classical baselines beyond Lego: the rectpack portfolio and extreme points (issue 6)."""

from __future__ import annotations

import importlib
import json
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import MissingDependencyError, SolveOptions, get_method
from sb3_r2.baselines import extreme_points as ep
from sb3_r2.baselines import rectpack_portfolio as rp
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import check_packing, orientations, packing_reward
from sb3_r2.experiments.cli import main


def _reward(items, res) -> float:
    return packing_reward(items, res.positions, res.sizes)


def _cost(ext) -> int:
    return ext[0] + ext[1] if len(ext) == 2 else ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2]


def reference_greedy(items: np.ndarray, order, support: bool) -> tuple[np.ndarray, np.ndarray]:
    """The extreme-point greedy of the module docstring in plain Python, to check the compiled kernels."""
    n, d = items.shape
    g = d - 1
    lo: list[tuple[int, ...]] = []
    hi: list[tuple[int, ...]] = []
    points = {(0,) * d}
    ext = (0,) * d
    pos, size = np.zeros((n, d), np.int64), np.zeros((n, d), np.int64)
    for i in order:
        best = None
        for e in points:
            for r, s in enumerate(orientations(items[i]).tolist()):
                foot = [j for j in range(len(lo)) if all(lo[j][a] < e[a] + s[a] and e[a] < hi[j][a] for a in range(g))]
                z = max([hi[j][g] for j in foot if hi[j][g] <= e[g]], default=0)
                if any(lo[j][g] < z + s[g] and hi[j][g] > z for j in foot):
                    continue
                p = (*e[:g], z)
                if support and z > 0:
                    on = [j for j in range(len(lo)) if hi[j][g] == z]
                    if not any(all(2 * lo[j][a] <= 2 * p[a] + s[a] <= 2 * hi[j][a] for a in range(g)) for j in on):
                        continue
                new_ext = tuple(max(ext[a], p[a] + s[a]) for a in range(d))
                key = (_cost(new_ext), z, z + s[g], *(p[a] for a in range(g - 1, -1, -1)), r)
                if best is None or key < best[0]:
                    best = (key, p, s, new_ext)
        _, p, s, ext = best
        pos[i], size[i] = p, s
        lo.append(p)
        hi.append(tuple(p[a] + s[a] for a in range(d)))
        k = len(lo) - 1
        for a in range(d):
            corner = list(lo[k])
            corner[a] = hi[k][a]
            for b in range(d):
                if b == a:
                    continue
                q = list(corner)
                q[b] = max(
                    [
                        hi[j][b]
                        for j in range(len(lo))
                        if hi[j][b] <= corner[b] and all(lo[j][c] <= corner[c] < hi[j][c] for c in range(d) if c != b)
                    ],
                    default=0,
                )
                points.add(tuple(q))
        points = {q for q in points if not any(all(lo[j][c] <= q[c] < hi[j][c] for c in range(d)) for j in range(len(lo)))}
    return pos, size


# ---------------------------------------------------------------- feasibility (hypothesis)
item_lists = st.integers(2, 3).flatmap(
    lambda d: st.lists(st.tuples(*[st.integers(1, 6)] * d), min_size=1, max_size=9).map(lambda x: np.array(x, np.int64))
)


@settings(max_examples=40, deadline=None)
@given(
    dim=st.integers(2, 3),
    n=st.integers(1, 16),
    seed=st.integers(0, 10_000),
    support=st.booleans(),
    starts=st.integers(1, 3),
    beam=st.integers(1, 3),
)
def test_ep_generated_packings_are_feasible(dim, n, seed, support, starts, beam):
    items = generate(dim, n, 10, seed)
    res = ep.solve(items, dim, SolveOptions(starts=starts, beam=beam, seed=seed, support=support))
    assert check_packing(items, res.positions, res.sizes, support=support) == []


@settings(max_examples=40, deadline=None)
@given(items=item_lists, support=st.booleans(), beam=st.integers(1, 3))
def test_ep_arbitrary_items_are_feasible(items, support, beam):
    dim = items.shape[1]
    res = ep.solve(items, dim, SolveOptions(starts=2, beam=beam, support=support, extra={"lego": False}))
    assert check_packing(items, res.positions, res.sizes, support=support) == []


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 25), seed=st.integers(0, 10_000), support=st.booleans())
def test_rectpack_generated_packings_are_feasible(n, seed, support):
    items = generate(2, n, 10, seed)
    res = rp.solve(items, 2, SolveOptions(support=support))
    assert check_packing(items, res.positions, res.sizes, support=support) == []


@settings(max_examples=40, deadline=None)
@given(items=st.lists(st.tuples(st.integers(1, 9), st.integers(1, 9)), min_size=1, max_size=14), support=st.booleans())
def test_rectpack_arbitrary_items_are_feasible(items, support):
    items = np.array(items, np.int64)
    res = rp.solve(items, 2, SolveOptions(time_limit=0.3, support=support))
    assert check_packing(items, res.positions, res.sizes, support=support) == []


# ---------------------------------------------------------------- ep: greedy, beam, Lego
@settings(max_examples=25, deadline=None)
@given(items=item_lists, support=st.booleans(), perm_seed=st.integers(0, 1000))
def test_ep_beam_one_is_the_reference_greedy(items, support, perm_seed):
    order = np.random.default_rng(perm_seed).permutation(len(items))
    got = ep.ep_pack(items, order, beam=1, support=support)
    want = reference_greedy(items, order, support)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("dim,n,seed", [(d, n, s) for d in (2, 3) for n in (8, 15) for s in range(3)])
@pytest.mark.parametrize("beam", [2, 5])
def test_ep_beam_is_never_worse_than_the_greedy(dim, n, seed, beam):
    items = generate(dim, n, 10, seed)
    order = ep.item_orders(items, 1, 0)[0]
    greedy = packing_reward(items, *ep.ep_pack(items, order, beam=1))
    wide = ep.ep_pack(items, order, beam=beam)
    assert check_packing(items, *wide) == []
    assert packing_reward(items, *wide) >= greedy - 1e-12


LEGO_SET = [(d, n, s) for d in (2, 3) for n in (10, 20) for s in range(4)]


@pytest.mark.parametrize("dim,n,seed", LEGO_SET)
def test_ep_is_never_worse_than_lego_per_instance(dim, n, seed):
    """By design: the Lego packing is one of ep's candidates."""
    items = generate(dim, n, 10, 100 + seed)
    lego = get_method("lego")(items, dim, SolveOptions())
    res = ep.solve(items, dim, SolveOptions(starts=2))
    assert _reward(items, res) >= _reward(items, lego) - 1e-12


@pytest.mark.parametrize("dim", [2, 3])
def test_ep_alone_beats_lego_on_mean(dim):
    """Without the Lego candidate, the greedy itself beats Lego on the mean of a fixed set."""
    ep_r, lego_r = [], []
    for _, n, seed in (x for x in LEGO_SET if x[0] == dim):
        items = generate(dim, n, 10, 100 + seed)
        lego_r.append(_reward(items, get_method("lego")(items, dim, SolveOptions())))
        ep_r.append(_reward(items, ep.solve(items, dim, SolveOptions(extra={"lego": False}))))
    assert np.mean(ep_r) > np.mean(lego_r) + 0.02


def test_ep_multi_start_orders_and_determinism():
    items = generate(3, 12, 10, 7)
    orders = ep.item_orders(items, 6, seed=3)
    assert len(orders) == 6
    assert all(sorted(o.tolist()) == list(range(12)) for o in orders)
    vol = np.prod(items, axis=1)
    assert np.all(np.diff(vol[orders[0]]) <= 0)
    assert all(np.array_equal(a, b) for a, b in zip(orders, ep.item_orders(items, 6, seed=3)))
    opts = SolveOptions(starts=6, beam=2, seed=3)
    a, b = ep.solve(items, 3, opts), ep.solve(items, 3, opts)
    np.testing.assert_array_equal(a.positions, b.positions)
    more = ep.solve(items, 3, SolveOptions(starts=1, seed=3))
    assert _reward(items, a) >= _reward(items, more) - 1e-12


def test_ep_respects_time_limit():
    items = generate(3, 30, 10, 1)
    res = ep.solve(items, 3, SolveOptions(starts=500, beam=4, time_limit=0.2))
    assert 1 <= res.extra["starts_run"] < 500
    assert check_packing(items, res.positions, res.sizes) == []


# ---------------------------------------------------------------- rectpack
@pytest.mark.parametrize("n", [5, 10, 20])
@pytest.mark.parametrize("seed", range(4))
def test_rectpack_is_perfect_on_small_generated_instances(n, seed):
    items = generate(2, n, 10, 500 + seed)
    res = rp.solve(items, 2, SolveOptions())
    assert _reward(items, res) == 1.0
    assert res.extra["optimal"] is True


def test_rectpack_rejects_3d():
    with pytest.raises(ValueError, match="dim 2"):
        rp.solve(generate(3, 5, 10, 0), 3, SolveOptions())


def test_rectpack_time_limit_zero_still_returns_a_feasible_packing():
    items = generate(2, 30, 10, 0)
    res = rp.solve(items, 2, SolveOptions(time_limit=0.0))
    assert res.extra["tries"] == 0
    assert check_packing(items, res.positions, res.sizes) == []


def test_rectpack_missing_surfaces_as_module_not_found(monkeypatch):
    monkeypatch.setitem(sys.modules, "rectpack", None)  # makes `import rectpack` fail
    monkeypatch.delitem(sys.modules, "sb3_r2.baselines.rectpack_portfolio")
    with pytest.raises(ModuleNotFoundError) as e:
        importlib.import_module("sb3_r2.baselines.rectpack_portfolio")
    assert e.value.name == "rectpack"
    with pytest.raises(MissingDependencyError, match="rectpack"):
        get_method("rectpack")


def test_settle_rests_every_item_on_the_floor_or_a_top():
    # a wide plank floating over a narrow post: settling rests it on the post
    pos = np.array([[0, 0], [0, 5]])
    size = np.array([[1, 2], [6, 1]])
    settled = rp.settle(pos, size)
    np.testing.assert_array_equal(settled, [[0, 0], [0, 2]])
    assert rp._supported(settled, size) is False  # the plank's centre (x = 3) is not over the post


def test_upside_down_mirror_rescues_support():
    pos = np.array([[0, 0], [0, 5]])
    size = np.array([[1, 2], [6, 1]])
    out = rp._feasible(pos, size, support=True)
    # upside down the plank lies on the floor and the post stands on it
    np.testing.assert_array_equal(out, [[0, 1], [0, 0]])
    assert check_packing(np.array([[1, 2], [6, 1]]), out, size) == []


def test_combinations_cover_the_portfolio_once():
    combos = rp.combinations()
    assert len(combos) == len(set(combos)) == len(rp.ALGORITHMS) * len(rp.SORTS)
    assert combos[0] == (rp.ALGORITHMS[0], next(iter(rp.SORTS)))


# ---------------------------------------------------------------- ep-cpsat and the CLI
def test_ep_cpsat_is_never_worse_than_ep():
    pytest.importorskip("sb3_r2.baselines.cpsat")
    items = generate(3, 6, 10, 4)
    opts = SolveOptions(time_limit=3.0, workers=1, starts=2, beam=2)
    base = ep.solve(items, 3, opts)
    res = get_method("ep-cpsat")(items, 3, opts)
    assert check_packing(items, res.positions, res.sizes) == []
    assert _reward(items, res) >= _reward(items, base) - 1e-12
    assert res.extra["ep_cost"] > 0


@pytest.mark.parametrize("dim,method", [(2, "ep"), (3, "ep"), (2, "rectpack")])
def test_cli_solve_end_to_end(tmp_path, dim, method, capsys):
    inst, out, lego_out = tmp_path / "inst.json", tmp_path / "sol.json", tmp_path / "lego.json"
    assert main(["generate", "--dim", str(dim), "--n-items", "7", "--count", "3", "--seed", "5", "--out", str(inst)]) == 0
    args = ["--instances", str(inst), "--quiet", "--starts", "3", "--beam", "2"]
    assert main(["solve", "--method", method, "--out", str(out), *args]) == 0
    assert main(["solve", "--method", "lego", "--out", str(lego_out), *args]) == 0
    assert f"{method}: mean reward" in capsys.readouterr().out
    items = [np.array(x["items"]) for x in json.loads(inst.read_text())["instances"]]
    sols = json.loads(out.read_text())["solutions"]
    lego = json.loads(lego_out.read_text())["solutions"]
    assert len(sols) == 3
    for it, sol, lg in zip(items, sols, lego):
        placed = sorted(sol["placements"], key=lambda p: p["item"])
        pos = np.array([p["position"] for p in placed])
        size = np.array([p["size"] for p in placed])
        assert check_packing(it, pos, size) == []
        assert sol["reward"] == pytest.approx(packing_reward(it, pos, size))
        assert sol["reward"] >= lg["reward"] - 1e-12

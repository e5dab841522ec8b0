"""Valid instances larger than the generator's default square/cube are solved, and ``ep`` on a huge instance
keeps its time limit and shows progress (issue 19, item 5)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sb3_r2.baselines import SolveOptions, get_method
from sb3_r2.baselines import extreme_points as ep
from sb3_r2.envs import BinPackEnv, check_packing, generate
from sb3_r2.envs.binpack import default_side


@pytest.fixture(scope="module")
def items_150():
    # ``sb3-r2 generate --dim 2 --n-items 150 --side 20``: more items than a side-10 square holds
    return generate(2, 150, 20, np.random.default_rng(0))


@pytest.mark.parametrize("method", ["lego", "random", "ep", "mcts", "r2-net", "rectpack"])
def test_every_solver_packs_150_items_in_2d(items_150, method):
    # each failed with "n_items must be an integer in [1, side**dim]": their envs had the default side 10
    opts = SolveOptions(time_limit=0.5, simulations=2, workers=1)
    res = get_method(method)(items_150, 2, opts)
    assert check_packing(items_150, res.positions, res.sizes) == []


def test_sized_for_accepts_any_item_count():
    assert default_side(2, 100) == 10 and default_side(2, 101) == 11 and default_side(2, 150) == 13
    assert default_side(3, 1000) == 10 and default_side(3, 1001) == 11 and default_side(2, 10**6) == 1000
    env = BinPackEnv.sized_for(2, 150, support=False)
    assert (env.n_items, env.side, env.support) == (150, 13, False)
    env.reset(seed=0)  # and it can generate instances of that size too
    with pytest.raises(ValueError, match="n_items must be a positive integer"):
        BinPackEnv.sized_for(2, 0)


def _feasible_2d(items: np.ndarray, pos: np.ndarray, size: np.ndarray) -> bool:
    """Vectorised overlap and support check (``check_packing`` is quadratic in Python)."""
    if not (np.sort(size, axis=1) == np.sort(items, axis=1)).all() or (pos < 0).any():
        return False
    lo, hi = pos, pos + size
    for i in range(0, len(items), 500):
        a, b = lo[i : i + 500, None], hi[i : i + 500, None]
        over = (a < hi[None]).all(-1) & (lo[None] < b).all(-1)
        over[np.arange(len(a)), np.arange(i, i + len(a))] = False
        if over.any():
            return False
        c2 = 2 * a[..., 0] + (b - a)[..., 0]
        ok = (hi[None, :, 1] == a[..., 1]) & (2 * lo[None, :, 0] <= c2) & (c2 <= 2 * hi[None, :, 0])
        if not (ok.any(1) | (a[:, 0, 1] == 0)).all():
            return False
    return True


def test_ep_on_a_huge_instance_keeps_the_time_limit():
    # the first start used to run to the end, ignoring --time-limit (10**6 items: no end in sight)
    items = np.random.default_rng(0).integers(1, 11, size=(5000, 2))
    t0 = time.perf_counter()
    res = ep.solve(items, 2, SolveOptions(time_limit=0.3))
    assert time.perf_counter() - t0 < 2.0
    assert res.extra["timed_out"] is True and res.extra["starts_run"] == 1
    assert _feasible_2d(items, res.positions, res.sizes)


def test_ep_cut_short_completes_with_a_row_on_the_floor():
    items = generate(3, 30, 10, np.random.default_rng(1))
    order = ep.item_orders(items, 1, 0)[0]
    cut = []
    pos, size = ep.ep_pack(items, order, deadline=time.perf_counter() - 1, complete=True, on_cut=lambda: cut.append(1))
    assert cut == [1] and check_packing(items, pos, size) == []
    assert (pos[:, 2] == 0).all()
    assert ep.ep_pack(items, order, deadline=time.perf_counter() - 1) is None  # without complete, as before


def test_ep_shows_progress(capsys):
    items = generate(2, 20, 10, np.random.default_rng(0))
    ep.solve(items, 2, SolveOptions(starts=2, extra={"progress": True}))
    err = capsys.readouterr().err
    assert "ep start 1/2" in err and "ep start 2/2" in err and "/20 [" in err
    ep.solve(items, 2, SolveOptions(starts=2))  # small instances: no bar unless asked
    assert capsys.readouterr().err == ""
    seen = []
    ep.ep_pack(items, ep.item_orders(items, 1, 0)[0], progress=seen.append)
    assert seen == list(range(21))


def test_ep_without_time_limit_is_unchanged():
    items = generate(3, 20, 10, np.random.default_rng(2))
    res = ep.solve(items, 3, SolveOptions(starts=3, beam=2))
    assert "timed_out" not in res.extra and res.extra["starts_run"] == 3

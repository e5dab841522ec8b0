"""Large item sides: exact costs and volumes, the documented bound on sides, and memory that does not grow
with the coordinates (issue 19, item 4)."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from sb3_r2.baselines import SolveOptions, get_method
from sb3_r2.envs import BinPackEnv, check_packing, generate, packing_reward
from sb3_r2.envs.geometry import MAX_ITEM_SIDE, candidate_placements, ideal_cost, item_volumes, total_volume

SCALE = MAX_ITEM_SIDE // 10  # a side-10 instance times SCALE has sides up to exactly the bound


def exact_reward(items: np.ndarray, positions: np.ndarray, sizes: np.ndarray) -> float:
    """``C*/C`` from Python ints (no int64 anywhere), for comparison."""
    items, far = items.tolist(), (np.asarray(positions) + np.asarray(sizes)).max(axis=0).tolist()
    dim = len(far)
    vol = sum(int(np.prod([int(v) for v in it], dtype=object)) for it in items)
    cost = far[0] + far[1] if dim == 2 else far[0] * far[1] + far[1] * far[2] + far[0] * far[2]
    side = vol ** (1 / dim)
    return (2 * side if dim == 2 else 3 * side * side) / cost


def test_bound_is_documented_value():
    assert MAX_ITEM_SIDE == 100_000


def test_reward_of_sides_1e7_is_exact():
    # lego's reward for this 3D instance with sides 10**7 was 0.0247: the int64 volume had overflowed
    items = np.array([[10**7, 10**7, 10**7], [10**7, 10**7, 1]])
    pos = np.array([[0, 0, 0], [0, 0, 10**7]])
    assert packing_reward(items, pos, items) == pytest.approx(exact_reward(items, pos, items), rel=1e-14)
    assert packing_reward(items, pos, items) > 0.9999999


def test_sides_2_1e6_give_no_complex_number():
    # the volume overflowed to a negative number, whose cube root is complex: "type complex doesn't define __round__"
    items = np.array([[2_100_000] * 3, [2_100_000] * 3])
    pos = np.array([[0, 0, 0], [2_100_000, 0, 0]])
    assert packing_reward(items, pos, items) == pytest.approx(exact_reward(items, pos, items), rel=1e-14)
    assert total_volume(items) == 2 * 2_100_000**3
    np.testing.assert_array_equal(item_volumes(items), [2_100_000.0**3] * 2)


def test_ideal_cost_refuses_an_overflowed_volume():
    with pytest.raises(ValueError, match="non-negative"):
        ideal_cost(-5.0, 3)
    assert ideal_cost(10**30, 3) == pytest.approx(3e20)
    assert ideal_cost(27 * 10**45, 3) == 3.0 * (3 * 10**15) ** 2  # an exact perfect cube beyond float precision


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("method", ["lego", "ep", "random"])
def test_sides_at_the_bound_pack_exactly_as_scaled_small_sides(dim, method):
    # the candidate rule and the costs are scale invariant, so the scaled instance must give the scaled
    # packing and the same reward, recomputed exactly
    items = generate(dim, 10, 10, np.random.default_rng(dim))
    big = items * SCALE
    assert big.max() == MAX_ITEM_SIDE
    small = get_method(method)(items, dim, SolveOptions())
    res = get_method(method)(big, dim, SolveOptions())
    np.testing.assert_array_equal(res.positions, small.positions * SCALE)
    np.testing.assert_array_equal(res.sizes, small.sizes * SCALE)
    assert check_packing(big, res.positions, res.sizes) == []
    reward = packing_reward(big, res.positions, res.sizes)
    assert reward == pytest.approx(exact_reward(big, res.positions, res.sizes), rel=1e-12)
    assert reward == pytest.approx(packing_reward(items, small.positions, small.sizes), rel=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_env_reward_at_the_bound_equals_the_recomputed_reward(dim):
    big = generate(dim, 8, 10, np.random.default_rng(0)) * SCALE
    env = BinPackEnv(dim=dim, instances=[big])
    env.reset()
    done = False
    while not done:
        _, reward, done, _, info = env.step(0)
    pos, size = env.packing()
    assert reward == pytest.approx(exact_reward(big, pos, size), rel=1e-12)
    assert info["ideal_cost"] == pytest.approx(ideal_cost(total_volume(big), dim), rel=1e-15)


# the value or the bound, in whichever words: instance parsing (instances.parse_items) may check it first
TOO_LARGE = r"100001|100000|100_000|10\*\*5"


@pytest.mark.parametrize("dim", [2, 3])
def test_sides_above_the_bound_are_refused(dim):
    over = np.full((2, dim), 3)
    over[1, 0] = MAX_ITEM_SIDE + 1
    with pytest.raises(ValueError, match=rf"(instances\[0\]|instance 'i0').*({TOO_LARGE})") as e:
        BinPackEnv(dim=dim, instances=[over])
    assert "\n" not in str(e.value)
    env = BinPackEnv(dim=dim, n_items=5)
    with pytest.raises(ValueError, match=rf"options\['items'\].*({TOO_LARGE})"):
        env.reset(options={"items": over})
    ok = over.copy()
    ok[1, 0] = MAX_ITEM_SIDE
    env.reset(options={"items": ok})
    for method in ("lego", "ep", "random", "cpsat") + (("rectpack",) if dim == 2 else ()):
        with pytest.raises(ValueError, match=TOO_LARGE):
            get_method(method)(over, dim, SolveOptions(time_limit=1.0, workers=1))


def test_candidate_memory_does_not_grow_with_the_coordinates():
    # the kernel allocated tables indexed by the x extent's value: 2D sides of 10**12 gave a MemoryError
    # (and 10**9 reached 15 GB); called directly, past the env's bound on sides
    for side in (10, 10**12):
        pos = np.array([[0, 0, 0], [0, 0, 0]], np.int64)
        size = np.array([[side, 1, side], [side, 1, 2 * side]], np.int64)
        placed = np.array([True, False])
        o_size = np.array([[side, 1, 2 * side], [2 * side, 1, side]], np.int64)
        rows, cpos = candidate_placements(pos, size, placed, o_size, np.array([1, 1]), np.array([0, 1]), flat=True)
        assert sorted(map(tuple, cpos.tolist())) == [(0, 0, side), (0, 0, side), (side, 0, 0), (side, 0, 0)]


def _peak_mb(fn) -> float:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()


def test_rectpack_memory_does_not_grow_with_the_coordinates():
    # it built a (bin widths x items) table, and the widths run up to the sum of the sides
    big = generate(2, 40, 10, np.random.default_rng(0)) * SCALE
    peak = _peak_mb(lambda: get_method("rectpack")(big, 2, SolveOptions(time_limit=0.5)))
    assert peak < 150


def test_cpsat_3d_at_the_bound_stays_within_time_and_memory():
    # the bin enumeration built an (extent x extent) grid and a list of every bin: a MemoryError at these sides
    big = generate(3, 6, 10, np.random.default_rng(0)) * SCALE
    t0 = time.perf_counter()
    res = get_method("cpsat")(big, 3, SolveOptions(time_limit=1.5, workers=1))
    assert time.perf_counter() - t0 < 10
    assert res.extra["feasible"] and check_packing(big, res.positions, res.sizes) == []


@pytest.mark.parametrize("dim", [2, 3])
def test_rendering_does_not_grow_with_the_coordinates(dim):
    big = generate(dim, 4, 10, np.random.default_rng(0)) * SCALE
    env = BinPackEnv(dim=dim, instances=[big], render_mode="rgb_array")
    env.reset()
    env.step(0)
    img = env.render()
    assert max(img.shape[:2]) < 2200
    env.render_mode = "ansi"
    assert "too large to draw as text" in env.render()

"""The ``uniform`` and ``mixed`` instance families (:mod:`sb3_r2.envs.generator`): bounds, seeds, the env keyword and
``sb3-r2 generate --generator``, with one clear line on a bad bound."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.envs import BinPackEnv, load_instances
from sb3_r2.envs.generator import check_generator, generate, generate_set, generate_uniform, generator_header
from sb3_r2.envs.instances import MAX_ITEM_SIDE
from sb3_r2.experiments.cli import main


@settings(max_examples=60, deadline=None)
@given(
    dim=st.sampled_from([2, 3]),
    n=st.integers(1, 60),
    lo=st.integers(1, 40),
    width=st.integers(0, 40),
    seed=st.integers(0, 2**32 - 1),
)
def test_uniform_edges_stay_in_bounds_and_follow_the_seed(dim, n, lo, width, seed):
    hi = lo + width
    items = generate_uniform(dim, n, lo, hi, seed)
    assert items.shape == (n, dim) and items.dtype == np.int64
    assert items.min() >= lo and items.max() <= hi
    assert np.array_equal(items, generate_uniform(dim, n, lo, hi, seed))


def test_uniform_edges_cover_the_whole_range_independently():
    items = generate_uniform(3, 5000, 2, 15, 0)
    assert set(np.unique(items).tolist()) == set(range(2, 16))  # both ends are drawn
    counts = np.bincount(items.ravel(), minlength=16)[2:]
    assert counts.min() > 0.8 * counts.mean()  # about uniform: 15000 draws over 14 values
    assert abs(np.corrcoef(items[:, 0], items[:, 1])[0, 1]) < 0.05  # the edges of an item are independent
    assert not np.array_equal(generate_uniform(3, 20, 2, 15, 1), generate_uniform(3, 20, 2, 15, 2))
    assert np.array_equal(generate_uniform(2, 4, 7, 7, 3), np.full((4, 2), 7))  # a one-value range


@pytest.mark.parametrize(
    "lo, hi, match",
    [(0, 5, "edge_min must be at least 1"), (6, 5, "edge_min must be at most edge_max"), (2, MAX_ITEM_SIDE + 1, "edge_max")],
)
def test_uniform_refuses_bad_bounds(lo, hi, match):
    with pytest.raises(ValueError, match=match):
        generate_uniform(2, 5, lo, hi, 0)
    with pytest.raises(ValueError, match=match):
        BinPackEnv(dim=2, n_items=5, generator="uniform", edge_min=lo, edge_max=hi)


def test_generator_keywords_are_checked():
    with pytest.raises(ValueError, match="needs edge_min and edge_max"):
        check_generator("uniform", 2, 5)
    with pytest.raises(ValueError, match="not cut"):
        check_generator("cut", 2, 5, 10, 2, 15)
    with pytest.raises(ValueError, match="one of cut, uniform, mixed"):
        BinPackEnv(dim=2, n_items=5, generator="random")
    with pytest.raises(ValueError, match="edge_min must be an integer"):
        generate_uniform(2, 5, 2.5, 15, 0)


def test_mixed_sets_hold_half_of_each_family():
    header = generator_header("mixed", 30, 2, 15)
    items = generate_set(header, 3, 20, 6, np.random.default_rng(0))
    # cut instances fill the side-30 cube exactly, uniform ones almost never do
    volumes = [int(np.prod(x, axis=1).sum()) for x in items]
    assert [v == 27_000 for v in volumes] == [True, False] * 3
    assert all(x[:].min() >= 2 and x.max() <= 15 for x in items[1::2])


def test_a_cut_set_is_the_one_of_earlier_versions():
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    got = generate_set(generator_header("cut", 10), 2, 12, 3, rng_a)
    assert all(np.array_equal(g, generate(2, 12, 10, rng_b)) for g in got)


def test_env_plays_uniform_instances_by_seed():
    env = BinPackEnv(dim=3, n_items=30, generator="uniform", edge_min=2, edge_max=15)
    assert env.generator == "uniform" and (env.edge_min, env.edge_max) == (2, 15)
    env.reset(seed=4)
    first = env.get_state().inst.items.copy()
    assert first.shape == (30, 3) and first.min() >= 2 and first.max() <= 15
    env.reset(seed=4)
    assert np.array_equal(env.get_state().inst.items, first)
    # uniform instances are not cut from a square/cube: no side**dim cap on the item count
    big = BinPackEnv(dim=2, n_items=150, side=10, generator="uniform", edge_min=1, edge_max=3)
    big.reset(seed=0)
    assert len(big.get_state().inst.items) == 150
    with pytest.raises(ValueError, match="side\\*\\*dim"):
        BinPackEnv(dim=2, n_items=150, side=10, generator="mixed", edge_min=1, edge_max=3)


def test_mixed_env_draws_both_families():
    env = BinPackEnv(dim=2, n_items=8, side=10, generator="mixed", edge_min=2, edge_max=6)
    perfect = []
    for k in range(40):
        env.reset(seed=k)
        perfect.append(int(np.prod(env.get_state().inst.items, axis=1).sum()) == 100)
    assert 5 < sum(perfect) < 35


def test_generate_command_writes_the_family(tmp_path):
    out = tmp_path / "u.json"
    argv = ["generate", "--dim", "3", "--n-items", "20", "--generator", "uniform", "--edge-min", "2", "--edge-max", "15"]
    assert main([*argv, "--count", "4", "--seed", "3", "--out", str(out)]) == 0
    inst = load_instances(out)
    assert inst.generator == {"name": "uniform", "edge_min": 2, "edge_max": 15}
    assert all(x.shape == (20, 3) and x.min() >= 2 and x.max() <= 15 for x in inst.items)
    again = tmp_path / "again.json"
    assert main([*argv, "--count", "4", "--seed", "3", "--out", str(again)]) == 0
    assert json.loads(again.read_text()) == json.loads(out.read_text())  # deterministic by seed
    # the default stays cut
    cut = tmp_path / "cut.json"
    assert main(["generate", "--dim", "2", "--n-items", "7", "--count", "2", "--out", str(cut)]) == 0
    assert load_instances(cut).generator == {"name": "cut", "side": 10}
    assert all(int(np.prod(x, axis=1).sum()) == 100 for x in load_instances(cut).items)


@pytest.mark.parametrize(
    "flags, needle",
    [
        (["--generator", "uniform"], "needs --edge-min and --edge-max"),
        (["--generator", "uniform", "--edge-min", "5", "--edge-max", "4"], "--edge-min must be at most --edge-max"),
        (["--generator", "uniform", "--edge-min", "2", "--edge-max", str(MAX_ITEM_SIDE + 1)], f"at most {MAX_ITEM_SIDE}"),
        (["--generator", "uniform", "--edge-min", "2", "--edge-max", "5", "--side", "30"], "--side applies to"),
        (["--edge-min", "2", "--edge-max", "5"], "not cut"),
        (["--generator", "mixed", "--side", "30"], "--generator mixed needs --edge-min"),
    ],
)
def test_generate_command_refuses_bad_bounds_in_one_line(tmp_path, one_line_error, flags, needle):
    out = tmp_path / "x.json"
    assert main(["generate", "--dim", "2", "--n-items", "5", *flags, "--out", str(out)]) == 2
    one_line_error(needle)
    assert not out.exists()


def test_generate_command_refuses_an_edge_below_one(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["generate", "--dim", "2", "--n-items", "5", "--generator", "uniform", "--edge-min", "0", "--edge-max", "3",
              "--out", str(tmp_path / "x.json")])  # fmt: skip
    assert e.value.code == 2 and "--edge-min: must be >= 1" in capsys.readouterr().err

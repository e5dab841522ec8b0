"""TSP bounds: the city cap (:data:`MAX_CITIES`) and the coordinate bound (:data:`MAX_COORDINATE`) refuse an
instance in one line naming the file and the instance, and the heuristics read distances from the coordinates
(O(n) memory) with the matrix's exact values."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.tsp.heuristics import farthest_insertion, solve_nearest, two_opt
from sb3_r2.envs.tsp import MAX_CITIES, MAX_COORDINATE, TSPEnv, TSPInstanceSet, check_coords, load_tsp_instances
from sb3_r2.envs.tsp.env import nearest_neighbour_tour
from sb3_r2.envs.tsp.instances import InstanceFileError
from sb3_r2.envs.tsp.tours import CoordinateDistances, distance_matrix


def write_tsp(path, coords_by_id) -> str:
    instances = [{"id": i, "coords": c} for i, c in coords_by_id.items()]
    path.write_text(json.dumps({"format": "sb3-r2/instances@1", "problem": "tsp", "instances": instances}))
    return str(path)


def solve_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sb3_r2", "solve", "--problem", "tsp", "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    "coords, match",
    [
        (np.random.default_rng(0).random((MAX_CITIES + 1, 2)).tolist(), f"{MAX_CITIES + 1} cities, above the largest"),
        ([[0, 0], [1, 1], [1e200, 0]], "city 2 has a coordinate .* beyond the largest supported magnitude"),
        ([[0, 0], [1, 1], [0, -1e13]], "city 2 has a coordinate"),
    ],
    ids=["cap+1", "1e200", "-1e13"],
)
def test_solve_refuses_an_instance_beyond_the_bounds_in_one_line(tmp_path, coords, match):
    path = write_tsp(tmp_path / "i.json", {"ok": [[0, 0], [1, 0], [0, 1]], "bad": coords})
    r = solve_cli("--method", "nearest", "--instances", path, "--out", str(tmp_path / "o.json"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and path in lines[0] and "instance 'bad'" in lines[0], r.stderr
    assert re.search(match, lines[0]), lines[0]
    assert not (tmp_path / "o.json").exists()


def test_instances_at_the_bounds_load_and_play(tmp_path):
    big = np.array([[MAX_COORDINATE, -MAX_COORDINATE], [-MAX_COORDINATE, MAX_COORDINATE], [0.0, 0.0], [MAX_COORDINATE, 0]])
    path = write_tsp(tmp_path / "i.json", {"edge": big.tolist()})
    inst = load_tsp_instances(path)
    env = TSPEnv(instances=inst, reward="nn_ratio")
    obs, _ = env.reset()
    done, reward = False, 0.0
    while not done:
        assert all(np.isfinite(v).all() for v in obs.values() if v.dtype != bool)
        obs, reward, done, _, info = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
    assert np.isfinite(info["length"]) and np.isfinite(reward)
    assert len(check_coords(np.zeros((MAX_CITIES, 2)))) == MAX_CITIES


def test_generate_refuses_more_cities_than_the_cap(tmp_path, capsys):
    from sb3_r2.experiments.cli import main

    out = tmp_path / "i.json"
    assert main(["generate", "--problem", "tsp", "--n-items", str(MAX_CITIES + 1), "--count", "1", "--out", str(out)]) == 2
    assert f"--n-items must be at most {MAX_CITIES}" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("make", [lambda: TSPEnv(n_cities=MAX_CITIES + 1), lambda: TSPEnv(n_cities=30_000)])
def test_env_refuses_more_cities_than_the_cap_before_allocating(make):
    with pytest.raises(ValueError, match=f"n_cities is .* cities, above the largest supported count, {MAX_CITIES}"):
        make()


def test_env_refuses_an_instance_set_built_in_code_above_the_cap():
    inst = TSPInstanceSet([np.zeros((3, 2)), np.zeros((MAX_CITIES + 1, 2))])
    with pytest.raises(ValueError, match=f"instances hold {MAX_CITIES + 1} cities, above the largest supported count"):
        TSPEnv(instances=inst)


def test_env_reset_refuses_huge_coordinates():
    env = TSPEnv(n_cities=3)
    with pytest.raises(ValueError, match="beyond the largest supported magnitude"):
        env.reset(options={"coords": [[0, 0], [1, 1], [1e200, 1e200]]})


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(3, 40),
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-9, 1.0, 1e6, MAX_COORDINATE]),
)
def test_coordinate_distances_equal_the_matrix_bit_for_bit(n, seed, scale):
    rng = np.random.default_rng(seed)
    coords = (rng.random((n, 2)) * 2 - 1) * scale
    d, lazy = distance_matrix(coords), CoordinateDistances(coords)
    i, j = int(rng.integers(n)), rng.integers(n, size=7)
    assert np.array_equal(lazy[i], d[i]) and np.array_equal(lazy[i, j], d[i, j]) and lazy[i, int(j[0])] == d[i, j[0]]
    assert np.array_equal(lazy[j, j[::-1]], d[j, j[::-1]])
    # the heuristics find the same tours from either
    assert np.array_equal(nearest_neighbour_tour(lazy), nearest_neighbour_tour(d))
    assert np.array_equal(farthest_insertion(lazy), farthest_insertion(d))
    start = nearest_neighbour_tour(d)
    assert np.array_equal(two_opt(start, lazy), two_opt(start, d))


def test_distance_matrix_in_row_blocks_equals_the_direct_formula():
    coords = np.random.default_rng(1).random((1100, 2))  # more than one block of rows
    d = coords[:, None, :] - coords[None, :, :]
    assert np.array_equal(distance_matrix(coords), np.sqrt((d * d).sum(axis=-1)))


def test_nearest_needs_no_distance_matrix():
    n = 3000
    coords = np.random.default_rng(2).random((n, 2))
    tracemalloc.start()
    try:
        tour = solve_nearest(coords, SolveOptions()).tour
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert sorted(tour.tolist()) == list(range(n))
    assert peak < n * n * 8 / 20, peak  # a matrix would be 72 MB; rows are kilobytes


def test_bad_tsp_file_error_is_an_instance_file_error(tmp_path):
    path = write_tsp(tmp_path / "i.json", {"q": [[0, 0], [1, 1], [2e12, 0]]})
    with pytest.raises(InstanceFileError, match="instance 'q': coords: city 2"):
        load_tsp_instances(path)

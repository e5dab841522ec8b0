"""Instance generator (appendix A) and the instance/solution file formats."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.envs import (
    InstanceFileError,
    InstanceSet,
    Solution,
    check_packing,
    generate,
    load_instances,
    load_solutions,
    packing_reward,
    save_instances,
    save_solutions,
)
from sb3_r2.envs.instances import PARTIAL_FORMAT
from sb3_r2.envs.partial_solutions import append_solution, load_appended_solutions, open_appended_solutions


@settings(max_examples=60, deadline=None)
@given(dim=st.sampled_from([2, 3]), side=st.integers(2, 30), n=st.integers(1, 60), seed=st.integers(0, 2**32 - 1))
def test_generator_cuts_the_square_exactly(dim, side, n, seed):
    n = min(n, side**dim)
    items, pos, sizes = generate(dim, n, side, seed, return_solution=True)
    assert items.shape == (n, dim) and items.dtype == np.int64
    assert (items >= 1).all()
    assert int(np.prod(items, axis=1).sum()) == side**dim
    assert check_packing(items, pos, sizes) == []
    assert ((pos + sizes) <= side).all()
    assert packing_reward(items, pos, sizes) == 1.0


def test_generator_is_seeded_and_prefers_central_cuts():
    a = generate(3, 10, 10, 5)
    np.testing.assert_array_equal(a, generate(3, 10, 10, 5))
    assert not np.array_equal(a, generate(3, 10, 10, 6))
    # one cut of a 10-square at p has weight min(p, 10 - p): the smaller piece's width m is 4 with
    # probability 8/25 and 1 with probability 2/25 (uniform cuts would give both 2/9)
    first = [int(generate(2, 2, 10, s).min()) for s in range(400)]
    counts = np.bincount(first, minlength=10)
    assert counts[4] > 2.5 * counts[1] and counts[5] > 1.5 * counts[1]


@pytest.mark.parametrize("bad", [dict(dim=1), dict(n_items=0), dict(n_items=101, dim=2), dict(side=0)])
def test_generator_bad_arguments(bad):
    kw = dict(dim=2, n_items=5, side=10)
    kw.update(bad)
    with pytest.raises(ValueError):
        generate(**kw)


@pytest.mark.parametrize("dim", [2, 3])
def test_instances_round_trip(tmp_path, dim):
    inst = InstanceSet(dim, [generate(dim, k, 10, k) for k in (3, 5, 7)], ids=["a", "b", "c"])
    path = tmp_path / "x.json"
    save_instances(path, inst)
    data = json.loads(path.read_text())
    assert data["format"] == "sb3-r2/instances@1" and data["dim"] == dim
    assert data["instances"][0]["id"] == "a" and len(data["instances"][0]["items"][0]) == dim
    back = load_instances(path)
    assert back.ids == inst.ids
    for x, y in zip(back.items, inst.items):
        np.testing.assert_array_equal(x, y)


def test_solutions_round_trip(tmp_path):
    items, pos, sizes = generate(2, 6, 10, 1, return_solution=True)
    sol = Solution("s0", pos, sizes, 1.0, 0.5, {"optimal": True})
    path = tmp_path / "s.json"
    save_solutions(path, 2, "lego", [sol])
    data = json.loads(path.read_text())
    assert data["format"] == "sb3-r2/solutions@1" and data["solver"] == "lego"
    p0 = data["solutions"][0]["placements"][0]
    assert set(p0) == {"item", "position", "size"}
    dim, solver, sols = load_solutions(path)
    assert (dim, solver) == (2, "lego")
    np.testing.assert_array_equal(sols[0].positions, pos)
    np.testing.assert_array_equal(sols[0].sizes, sizes)
    assert sols[0].reward == 1.0 and sols[0].extra == {"optimal": True}


def _sols(k: int) -> list[Solution]:
    packings = [generate(2, 3 + i, 10, i, return_solution=True)[1:] for i in range(k)]
    return [Solution(f"s{i}", pos, size, 1.0, 0.1 * i, {"optimal": i % 2 == 0}) for i, (pos, size) in enumerate(packings)]


@settings(max_examples=40, deadline=None)
@given(cut=st.floats(0, 1))
def test_appended_solutions_survive_a_kill_at_any_byte(tmp_path_factory, cut):
    """A kill mid-append loses at most the solution being written, and the next append starts a clean line."""
    path = tmp_path_factory.mktemp("append") / "cell.partial.jsonl"
    sols = _sols(4)
    for s in sols:
        append_solution(path, s)
    data = path.read_bytes()
    n = int(cut * len(data))
    path.write_bytes(data[:n])
    back = load_appended_solutions(path, 2)
    kept = data[:n].count(b"\n")  # the lines that were whole, newline included
    assert [s.id for s in back] == [s.id for s in sols[:kept]]
    for a, b in zip(back, sols):
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.sizes, b.sizes)
        assert (a.reward, a.seconds, a.extra) == (b.reward, b.seconds, b.extra)
    for s in sols[kept:]:  # the interrupted run goes on
        append_solution(path, s)
    assert [s.id for s in load_appended_solutions(path, 2)] == [s.id for s in sols]


def test_appended_solutions_missing_file_and_bad_middle_line(tmp_path):
    assert load_appended_solutions(tmp_path / "none.jsonl", 2) == []
    path = tmp_path / "bad.partial.jsonl"
    for s in _sols(2):
        append_solution(path, s)
    lines = path.read_text().split("\n")
    path.write_text("\n".join([lines[0], "{oops", lines[1], ""]))
    with pytest.raises(InstanceFileError, match="line 2: is not JSON"):
        load_appended_solutions(path, 2)


def test_open_appended_solutions_names_its_run(tmp_path):
    """The header is written once, survives a kill while it is written, is skipped by the reader, and a run
    with other settings is refused with what differs."""
    path = tmp_path / "run.partial.jsonl"
    run = {"method": "mcts", "dim": 2, "options": {"seed": 0, "simulations": (300,)}}
    assert open_appended_solutions(path, 2, run) == []
    header = path.read_text()
    assert json.loads(header) == {"format": PARTIAL_FORMAT, "run": {**run, "options": {"seed": 0, "simulations": [300]}}}
    path.write_text(header[:-7])  # killed while writing the header: nothing to keep, a fresh header
    assert open_appended_solutions(path, 2, run) == [] and path.read_text() == header
    sols = _sols(3)
    for s in sols:
        append_solution(path, s)
    assert [s.id for s in open_appended_solutions(path, 2, run)] == [s.id for s in sols] and path.read_text().count("\n") == 4
    assert [s.id for s in load_appended_solutions(path, 2)] == [s.id for s in sols]
    other = {**run, "options": {"seed": 1, "simulations": [300]}}
    with pytest.raises(InstanceFileError, match=r"another run \(options.seed 0 there, 1 here\)"):
        open_appended_solutions(path, 2, other)
    headerless = tmp_path / "headerless.partial.jsonl"  # whose solutions? refused, and left as it is
    append_solution(headerless, sols[0])
    before = headerless.read_bytes()
    with pytest.raises(InstanceFileError, match="line 1: is a solution, not the header"):
        open_appended_solutions(headerless, 2, other)
    assert headerless.read_bytes() == before


def _write(tmp_path, obj) -> str:
    p = tmp_path / "bad.json"
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return str(p)


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not valid JSON"),
        ([1, 2], "JSON object"),
        ({"format": "other", "dim": 2, "instances": []}, "format tag"),
        ({"format": "sb3-r2/instances@1", "dim": 4, "instances": []}, "dim"),
        ({"format": "sb3-r2/instances@1", "dim": 2, "instances": []}, "non-empty"),
        ({"format": "sb3-r2/instances@1", "dim": 2, "instances": [{"id": "q", "items": []}]}, "instance 'q'.*empty"),
        ({"format": "sb3-r2/instances@1", "dim": 2, "instances": [{"id": "q", "items": [[1, 2, 3]]}]}, "list of 2"),
        ({"format": "sb3-r2/instances@1", "dim": 2, "instances": [{"id": "q", "items": [[1, 2.5]]}]}, "non-integer"),
        ({"format": "sb3-r2/instances@1", "dim": 2, "instances": [{"id": "q", "items": [[1, "2"]]}]}, "non-integer"),
        ({"format": "sb3-r2/instances@1", "dim": 2, "instances": [{"id": "q", "items": [[0, 2]]}]}, "non-positive"),
        (
            {
                "format": "sb3-r2/instances@1",
                "dim": 2,
                "instances": [{"id": "q", "items": [[1, 1]]}, {"id": "q", "items": [[1, 1]]}],
            },
            "unique",
        ),
    ],
)
def test_malformed_instance_files_give_one_clear_error(tmp_path, content, message):
    path = _write(tmp_path, content)
    with pytest.raises(InstanceFileError, match=message) as e:
        load_instances(path)
    text = str(e.value)
    assert text.startswith(path) and "\n" not in text


def test_missing_file(tmp_path):
    with pytest.raises(InstanceFileError, match="cannot read"):
        load_instances(tmp_path / "nope.json")

"""TSPLIB input (sb3_r2.baselines.tsp.tsplib): the reader on hand-made files, TSPLIB's metric (published optimal
tours give exactly the published lengths), one-line errors on anything but EUC_2D, the shipped instance set, and
``sb3-r2 solve --problem tsp`` reading a .tsp file or a folder of them."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines.tsp.tsplib import (
    InstanceFileError,
    is_tsplib_input,
    load_tsplib,
    read_optima,
    read_tour,
    read_tsplib,
    scale_to_unit,
    tsplib_length,
)
from sb3_r2.envs.tsp import load_tsp_solutions, tour_length
from sb3_r2.experiments.cli import main

DATA = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / "tsplib"
SHIPPED = [
    "berlin52",
    "eil51",
    "eil76",
    "kroA100",
    "kroB100",
    "kroC100",
    "kroD100",
    "kroE100",
    "pr76",
    "rat99",
    "rd100",
    "st70",
]

TINY = """NAME: tiny4
TYPE : TSP
COMMENT : hand-made, nodes out of order
DIMENSION: 4
EDGE_WEIGHT_TYPE : EUC_2D
NODE_COORD_SECTION
 3 3.0 4.0
1 0 0
  2   3   0
4 0 4.0e0
EOF
"""


def write(tmp_path: Path, text: str, name: str = "x.tsp") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_the_reader_on_a_hand_made_file(tmp_path):
    inst = read_tsplib(write(tmp_path, TINY))
    assert inst.name == "tiny4" and inst.optimum is None
    np.testing.assert_array_equal(inst.coords, [[0, 0], [3, 0], [3, 4], [0, 4]])
    # a 3 x 4 rectangle: perimeter 14 whichever metric; the diagonal tour 0 2 1 3: 5 + 4 + 5 + 4
    assert tsplib_length(inst.coords, [0, 1, 2, 3]) == 14
    assert tsplib_length(inst.coords, [0, 2, 1, 3]) == 18
    np.testing.assert_allclose(inst.unit_coords(), [[0, 0], [0.75, 0], [0.75, 1], [0, 1]])
    # no EOF line, no NAME: the file's stem names it
    text = TINY.replace("NAME: tiny4\n", "").replace("EOF\n", "")
    assert read_tsplib(write(tmp_path, text, "stem.tsp")).name == "stem"


@pytest.mark.parametrize(
    ("coords", "length"),
    [
        ([[0, 0], [0, 2.5], [0, 5]], 11),  # nint(2.5) = 3, twice, and nint(5) = 5: 3 + 3 + 5 (not 10)
        ([[0, 0], [1.4, 0], [1.4, 1.4]], 1 + 1 + 2),  # 1.4 -> 1, 1.4 -> 1, 1.98 -> 2
        ([[0, 0], [0.49, 0], [0, 0.49]], 0 + 1 + 0),  # 0.49 -> 0, 0.693 -> 1, 0.49 -> 0
    ],
)
def test_tsplib_length_rounds_each_edge_to_the_nearest_integer(coords, length):
    assert tsplib_length(np.asarray(coords, float), [0, 1, 2]) == length


@pytest.mark.parametrize(("name", "optimum"), [("berlin52", 7542), ("kroA100", 21282)])
def test_a_published_optimal_tour_has_exactly_the_published_length(name, optimum):
    inst = read_tsplib(DATA / f"{name}.tsp")
    tour = read_tour(DATA / f"{name}.opt.tour", len(inst.coords))
    assert tsplib_length(inst.coords, tour) == optimum
    assert load_tsplib(DATA).by_name()[name].describe(tour) == {"tsplib_length": optimum, "optimum": optimum, "gap": 0.0}


def test_the_shipped_set_is_twelve_euc_2d_instances_of_51_to_100_cities_with_their_optima():
    assert is_tsplib_input(DATA) and not is_tsplib_input(DATA / "optima.json")
    got = load_tsplib(DATA)
    assert [t.name for t in got.instances] == SHIPPED
    assert all(51 <= len(t.coords) <= 100 and t.optimum is not None for t in got.instances)
    assert read_optima(DATA / "optima.json") == {t.name: t.optimum for t in got.instances}
    inst = got.instance_set()
    assert inst.ids == SHIPPED
    for c in inst.coords:  # in the unit square, touching both ends of its longer side
        assert c.min() == 0 and c.max() == 1


@settings(max_examples=50, deadline=None)
@given(
    st.integers(3, 30).flatmap(
        lambda n: st.tuples(
            st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)), min_size=n, max_size=n),
            st.permutations(list(range(n))),
        )
    )
)
def test_scaling_into_the_unit_square_keeps_every_tour_in_proportion(case):
    pts, perm = case
    c = np.asarray(pts, float)
    u = scale_to_unit(c)
    assert u.min() >= 0 and u.max() <= 1
    extent = float((c.max(axis=0) - c.min(axis=0)).max())
    if extent > 0:
        base = np.arange(len(c))
        # one factor for both axes: every tour's length is divided by the same number
        for tour in (base, np.asarray(perm)):
            assert math.isclose(tour_length(u, tour) * extent, tour_length(c, tour), rel_tol=1e-9, abs_tol=1e-6)


def _tiny_with(old: str, new: str) -> str:
    assert old in TINY
    return TINY.replace(old, new)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (_tiny_with("EUC_2D", "GEO"), "EDGE_WEIGHT_TYPE is 'GEO'; only EUC_2D"),
        (_tiny_with("EUC_2D", "ATT"), "only EUC_2D"),
        (_tiny_with("EUC_2D", "CEIL_2D"), "only EUC_2D"),
        (_tiny_with("EDGE_WEIGHT_TYPE : EUC_2D\n", ""), "has no EDGE_WEIGHT_TYPE"),
        (_tiny_with("TYPE : TSP", "TYPE : ATSP"), "TYPE is 'ATSP'"),
        (_tiny_with("TYPE : TSP", "TYPE : CVRP"), "only symmetric TSP"),
        (_tiny_with("DIMENSION: 4\n", ""), "has no DIMENSION"),
        (_tiny_with("DIMENSION: 4", "DIMENSION: four"), "DIMENSION is 'four', not an integer"),
        (_tiny_with("DIMENSION: 4", "DIMENSION: 2"), "DIMENSION is 2, expected 3"),
        (_tiny_with("DIMENSION: 4", "DIMENSION: 5"), "ends after 4 of DIMENSION = 5"),
        (_tiny_with("1 0 0", "2 0 0"), "node 2 appears twice"),
        (_tiny_with("1 0 0", "7 0 0"), "node number 7 is not in 1 .. DIMENSION = 4"),
        (_tiny_with("1 0 0", "one 0 0"), "node number 'one' is not an integer"),
        (_tiny_with("1 0 0", "1 0 __import__('os')"), "y is \"__import__('os')\", not a number"),
        (_tiny_with("1 0 0", "1 nan 0"), "x is 'nan', not a finite number"),
        (_tiny_with("1 0 0", "1 0 1e400"), "not a finite number"),
        (_tiny_with("1 0 0", "1 0 0 0"), "is not 'node x y'"),
        (_tiny_with("1 0 0", "1 0 2e12"), "beyond the largest supported magnitude"),
        (_tiny_with("NODE_COORD_SECTION", "EDGE_WEIGHT_SECTION"), "has a EDGE_WEIGHT_SECTION; only NODE_COORD_SECTION"),
        (_tiny_with("NODE_COORD_SECTION\n", ""), "is neither 'KEYWORD : value' nor a section"),
        (_tiny_with("COMMENT : hand-made, nodes out of order\n", "NAME : again\n"), "NAME is given twice"),
        ("NAME : empty\nTYPE : TSP\nDIMENSION : 4\nEDGE_WEIGHT_TYPE : EUC_2D\nEOF\n", "has no NODE_COORD_SECTION"),
    ],
)
def test_anything_but_a_euc_2d_instance_is_refused_in_one_line(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(InstanceFileError) as e:
        read_tsplib(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(path) and needle in msg, msg


def test_files_that_are_not_text_or_not_files_are_refused(tmp_path):
    (tmp_path / "bin.tsp").write_bytes(b"NAME : \xff\xfe\n")
    for path, needle in (
        (tmp_path / "bin.tsp", "not a text"),
        (tmp_path, "not a regular file"),
        (tmp_path / "no.tsp", "no such"),
    ):
        with pytest.raises(InstanceFileError, match=needle):
            read_tsplib(path)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("TOUR_SECTION\n1\n2\n2\n-1\n", "not a permutation of the nodes 1 .. 3"),
        ("TOUR_SECTION\n1\n2\n3\n", "not ended by -1"),
        ("TOUR_SECTION\n1\nx\n-1\n", "'x' is not a node number"),
        ("NAME : t\n1\n2\n3\n-1\n", "has no TOUR_SECTION"),
    ],
)
def test_bad_tour_files_are_refused(tmp_path, text, needle):
    with pytest.raises(InstanceFileError, match=needle):
        read_tour(write(tmp_path, text, "t.tour"), 3)


@pytest.mark.parametrize(
    ("data", "needle"), [([7542], "expected a JSON object"), ({"a": 1.5}, "positive integer"), ({"a": 0}, "positive")]
)
def test_bad_optima_files_are_refused(tmp_path, data, needle):
    with pytest.raises(InstanceFileError, match=needle):
        read_optima(write(tmp_path, json.dumps(data), "optima.json"))


def test_solve_reads_a_folder_of_tsp_files_and_reports_tsplib_lengths_and_gaps(tmp_path, capsys):
    folder = tmp_path / "lib"
    folder.mkdir()
    (folder / "tiny4.tsp").write_text(TINY)
    (folder / "berlin52.tsp").write_bytes((DATA / "berlin52.tsp").read_bytes())
    (folder / "optima.json").write_text(json.dumps({"berlin52": 7542}))  # none for tiny4
    out = str(tmp_path / "o.json")
    assert main(["solve", "--method", "2opt", "--instances", str(folder), "--out", out, "--quiet"]) == 0
    stdout = capsys.readouterr().out
    solver, sols = load_tsp_solutions(out)
    assert solver == "2opt" and [s.id for s in sols] == ["berlin52", "tiny4"]
    lib = load_tsplib(folder).by_name()
    for s in sols:  # the TSPLIB figures are those of the written tour, recomputed here
        want = tsplib_length(lib[s.id].coords, s.tour)
        assert s.extra["tsplib_length"] == want
        assert math.isclose(s.length, tour_length(lib[s.id].unit_coords(), s.tour))
        assert f"{s.id}: TSPLIB length {want}" in stdout
    berlin = sols[0].extra
    assert berlin["optimum"] == 7542 and berlin["gap"] == berlin["tsplib_length"] / 7542 - 1 and berlin["gap"] >= 0
    assert "optimum" not in sols[1].extra and "gap" not in sols[1].extra
    assert f"mean gap to the optimum {100 * berlin['gap']:.2f}% (1 of 2 with a known optimum)" in stdout
    # one .tsp file: the same tour as in the folder
    one = str(tmp_path / "one.json")
    assert main(["solve", "--method", "2opt", "--instances", str(folder / "berlin52.tsp"), "--out", one, "--quiet"]) == 0
    assert load_tsp_solutions(one)[1][0].tour.tolist() == sols[0].tour.tolist()


def test_solve_refuses_bad_tsplib_input_in_one_line(tmp_path, capsys):
    bad = write(tmp_path, _tiny_with("EUC_2D", "GEO"), "geo.tsp")
    good = write(tmp_path, TINY, "good.tsp")
    for argv, needle in (
        (["--instances", bad], "EDGE_WEIGHT_TYPE is 'GEO'"),
        (["--instances", good, "--problem", "binpack"], "is TSPLIB input (.tsp), not a bin-packing instances file"),
    ):
        capsys.readouterr()
        out = str(tmp_path / "o.json")
        assert main(["solve", "--method", "nearest", *argv, "--out", out, "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("sb3-r2 solve: error: ") and needle in err, err
        assert not os.path.exists(out)

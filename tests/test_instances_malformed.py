"""Hostile instance files: every malformed one is a single InstanceFileError line naming the file (and the
instance, where there is one), never a traceback, whatever JSON it holds; item sides are bounded by
``MAX_ITEM_SIDE``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_r2.envs import InstanceFileError, load_instances
from sb3_r2.envs.instances import INSTANCES_FORMAT, MAX_ITEM_SIDE, parse_items

ROOT = Path(__file__).resolve().parents[1]


def _doc(items_text: str, iid: str = '"q"') -> str:
    return f'{{"format": "{INSTANCES_FORMAT}", "dim": 2, "instances": [{{"id": {iid}, "items": {items_text}}}]}}'


def _load_error(tmp_path, text: str) -> str:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(InstanceFileError) as e:
        load_instances(path)
    msg = str(e.value)
    assert msg.startswith(str(path)) and "\n" not in msg and len(msg) < 400, msg
    return msg


@pytest.mark.parametrize(
    "side, problem",
    [
        ("Infinity", "non-finite"),
        ("-Infinity", "non-finite"),
        ("NaN", "non-finite"),
        ("1e400", "non-finite"),
        ("-1e400", "non-finite"),
        (str(MAX_ITEM_SIDE + 1), f"above the largest allowed, {MAX_ITEM_SIDE}"),
        (f"{MAX_ITEM_SIDE + 1}.0", "above the largest"),
        ("1" + "0" * 40, "above the largest"),
        ("-" + "9" * 40, "non-positive"),
        ("2.5", "non-integer"),
        ('"3"', "non-integer"),
        ("true", "non-integer"),
        ("null", "non-integer"),
        ("[1]", "non-integer"),
    ],
)
def test_a_bad_side_names_the_file_and_the_instance(tmp_path, side, problem):
    msg = _load_error(tmp_path, _doc(f"[[1, 2], [3, {side}]]"))
    assert "instance 'q'" in msg and "item 1" in msg and problem in msg, msg


@pytest.mark.parametrize("depth", [50, 5_000, 200_000])
def test_deep_nesting_is_one_line(tmp_path, depth):
    """Python's json recurses: very deep arrays raised RecursionError; the message quotes what it found, shortened."""
    nested = "[" * depth + "]" * depth
    msg = _load_error(tmp_path, _doc(f"[[1, 2], {nested}]"))
    assert "instance 'q'" in msg or "nested too deeply" in msg, msg
    msg = _load_error(tmp_path, nested)
    assert "JSON object" in msg or "nested too deeply" in msg, msg


def test_an_integer_of_too_many_digits_is_one_line(tmp_path):
    """Python refuses to parse integers of more than 4300 digits (a ValueError that is not a JSONDecodeError)."""
    _load_error(tmp_path, _doc("[[1, " + "7" * 5000 + "]]"))


@pytest.mark.parametrize("iid", ["null", "[1, 2]", '{"a": 1}', "1.5", "true", "[" * 400 + "]" * 400])
def test_an_id_must_be_a_string_or_an_integer(tmp_path, iid):
    msg = _load_error(tmp_path, _doc("[[1, 2]]", iid))
    assert "instance 0" in msg and "id" in msg


def test_ids_may_be_integers(tmp_path):
    path = tmp_path / "ok.json"
    path.write_text(_doc("[[1, 2]]", "7"))
    assert load_instances(path).ids == ["7"]


def test_long_values_are_quoted_short(tmp_path):
    msg = _load_error(tmp_path, _doc("[[1, 2], " + json.dumps(list(range(10_000))) + "]"))
    assert "expected a list of 2 sizes" in msg and "..." in msg


@pytest.mark.parametrize("side, ok", [(MAX_ITEM_SIDE - 1, True), (MAX_ITEM_SIDE, True), (MAX_ITEM_SIDE + 1, False)])
def test_the_side_bound_edges(tmp_path, side, ok):
    path = tmp_path / "edge.json"
    path.write_text(_doc(f"[[{side}, 1], [1, {side}]]"))
    if ok:
        np.testing.assert_array_equal(load_instances(path).items[0], [[side, 1], [1, side]])
        assert parse_items(np.array([[side, 1]]), 2).dtype == np.int64
    else:
        with pytest.raises(InstanceFileError, match=f"instance 'q': item 0 has a size {side} above"):
            load_instances(path)
        with pytest.raises(InstanceFileError, match="above the largest"):
            parse_items(np.array([[side, 1]]), 2)


def test_generate_refuses_a_side_above_the_bound(tmp_path, capsys):
    from sb3_r2.experiments.cli import main

    out = tmp_path / "big.json"
    assert main(["generate", "--dim", "2", "--n-items", "3", "--side", str(MAX_ITEM_SIDE + 1), "--out", str(out)]) == 2
    assert "--side" in capsys.readouterr().err and not out.exists()


# -- fuzz ------------------------------------------------------------------------------------------------------

_numbers = st.one_of(
    st.integers(-3, 12),
    st.sampled_from([0, MAX_ITEM_SIDE, MAX_ITEM_SIDE + 1, 2**63, -(2**63) - 1, 10**30]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1.0, 2.0, 0.5, float("nan"), float("inf"), -float("inf"), 1e300]),
)
_leaves = st.one_of(st.none(), st.booleans(), _numbers, st.text(max_size=8))
_json = st.recursive(
    _leaves, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=4), c, max_size=3), max_leaves=12
)
_item = st.one_of(st.lists(_numbers, min_size=1, max_size=4), _json)
_instance = st.one_of(
    st.fixed_dictionaries({"id": st.one_of(st.text(max_size=6), st.integers(), _json), "items": st.lists(_item, max_size=4)}),
    st.fixed_dictionaries({"items": st.one_of(st.lists(_item, max_size=4), _json)}),
    _json,
)
_document = st.one_of(
    st.fixed_dictionaries(
        {
            "format": st.one_of(st.just(INSTANCES_FORMAT), _json),
            "dim": st.one_of(st.sampled_from([2, 3]), _json),
            "instances": st.one_of(st.lists(_instance, max_size=3), _json),
        }
    ),
    _json,
)
_side = st.one_of(st.integers(1, 9), st.integers(1, 9), _numbers)
_nearly_valid = st.sampled_from([2, 3]).flatmap(
    lambda dim: st.fixed_dictionaries(
        {
            "format": st.just(INSTANCES_FORMAT),
            "dim": st.just(dim),
            "instances": st.lists(
                st.fixed_dictionaries(
                    {
                        "id": st.text(max_size=4),
                        "items": st.lists(st.lists(_side, min_size=dim, max_size=dim), min_size=1, max_size=5),
                    }
                ),
                min_size=1,
                max_size=3,
            ),
        }
    )
)
_document = st.one_of(_nearly_valid, _document)
# raw texts that json.dumps does not produce: overflowing literals, deep nesting, truncation
_raw = st.one_of(
    _document.map(json.dumps),
    st.tuples(_document.map(json.dumps), st.floats(0, 1)).map(lambda t: t[0][: int(len(t[0]) * t[1])]),
    st.sampled_from(["1e400", "-1e999", "[" * 100_000, "{" * 3000, '"\\ud800"', "\x00", ""]).map(
        lambda x: _doc(f"[[1, {x}]]") if x and x[0] in "1-" else x
    ),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(text=_raw)
def test_fuzz_load_instances_is_clean(tmp_path, text):
    """Any file: an InstanceSet of positive bounded int64 sides, or one InstanceFileError line naming the file."""
    path = tmp_path / "fuzz.json"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        inst = load_instances(path)
    except InstanceFileError as e:
        msg = str(e)
        assert msg.startswith(str(path)) and "\n" not in msg and len(msg) < 600, msg
        return
    assert inst.dim in (2, 3) and len(inst) >= 1 and len(set(inst.ids)) == len(inst.ids)
    for items in inst.items:
        assert items.dtype == np.int64 and items.shape[1] == inst.dim
        assert (items >= 1).all() and (items <= MAX_ITEM_SIDE).all()


_CLI_FUZZ = textwrap.dedent(
    """
    import contextlib, io, json, os, sys, tempfile
    from hypothesis import given, settings, HealthCheck
    sys.path.insert(0, os.environ["TESTS_DIR"])
    from test_instances_malformed import _raw
    from sb3_r2.experiments.cli import main

    folder = tempfile.mkdtemp()
    outcomes = {0: 0, 2: 0}

    @settings(max_examples=int(sys.argv[1]), deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(text=_raw)
    def run(text):
        path = os.path.join(folder, "inst.json")
        with open(path, "w", encoding="utf-8", errors="surrogatepass") as f:
            f.write(text)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["solve", "--method", "lego", "--instances", path, "--out", os.path.join(folder, "sol.json"),
                       "--quiet"])
        lines = err.getvalue().strip().splitlines()
        assert rc in (0, 2), (rc, err.getvalue())
        if rc == 2:
            assert len(lines) == 1 and lines[0].startswith("sb3-r2 solve: error: "), err.getvalue()
        outcomes[rc] += 1

    run()
    print(json.dumps(outcomes))
    """
)


def test_fuzz_solve_cli_in_a_subprocess(tmp_path):
    """``sb3-r2 solve`` on fuzzed files in a child process (a memory fault fails the test instead of pytest):
    exit 0, or exit 2 with one ``error:`` line; any traceback or other status fails."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env["TESTS_DIR"] = str(ROOT / "tests")
    proc = subprocess.run(
        [sys.executable, "-c", _CLI_FUZZ, "30"], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    outcomes = json.loads(proc.stdout.strip().splitlines()[-1])
    assert outcomes["0"] > 0 and outcomes["2"] > 0 and sum(outcomes.values()) == 30

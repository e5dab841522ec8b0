"""The JSON Schema of the bin-packing instances file: valid, shipped, and in agreement with ``load_instances``."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

jsonschema = pytest.importorskip("jsonschema", reason="the dev extra: pip install sb3-r2[dev]")

from sb3_r2.envs.instances import (  # noqa: E402
    INSTANCES_FORMAT,
    INSTANCES_SCHEMA,
    MAX_ITEM_SIDE,
    InstanceFileError,
    InstanceSet,
    load_instances,
    save_instances,
)

SCHEMA = json.loads(INSTANCES_SCHEMA.read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)
GOOD = {"format": INSTANCES_FORMAT, "problem": "binpack", "dim": 2, "instances": [{"id": "i0", "items": [[4, 5], [3, 4]]}]}


def _loads(tmp_path: Path, data) -> bool:
    path = tmp_path / "inst.json"
    path.write_text(json.dumps(data))
    try:
        load_instances(path)
    except InstanceFileError:
        return False
    return True


def test_the_schema_is_a_valid_draft_2020_12_schema_and_names_the_format():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    assert SCHEMA["properties"]["format"]["const"] == INSTANCES_FORMAT
    assert SCHEMA["$defs"]["side"]["maximum"] == MAX_ITEM_SIDE and str(MAX_ITEM_SIDE) in SCHEMA["$defs"]["side"]["description"]


def test_the_examples_of_the_schema_and_the_readme_are_valid_files(tmp_path):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    examples = [json.loads(x) for x in re.findall(r'^(\{"format": "sb3-r2/instances@1", "dim".*\})$', readme, re.M)]
    assert examples
    for example in [*SCHEMA["examples"], *examples]:
        assert VALIDATOR.is_valid(example) and _loads(tmp_path, example)


def _set(path: tuple, value):
    data = copy.deepcopy(GOOD)
    *head, last = path
    target = data
    for key in head:
        target = target[key]
    if value is _DELETE:
        del target[last]
    else:
        target[last] = value
    return data


_DELETE = object()

#: (what, file): each refused by the schema and by load_instances alike
MALFORMED = {
    "no format": _set(("format",), _DELETE),
    "another format": _set(("format",), "sb3-r2/solutions@1"),
    "a TSP file": _set(("problem",), "tsp"),
    "dim 4": _set(("dim",), 4),
    "dim true": _set(("dim",), True),
    "dim as a string": _set(("dim",), "2"),
    "no instances": _set(("instances",), _DELETE),
    "an empty instance list": _set(("instances",), []),
    "instances as an object": _set(("instances",), {"i0": [[1, 2]]}),
    "an instance that is a list": _set(("instances", 0), [[1, 2]]),
    "no items": _set(("instances", 0, "items"), _DELETE),
    "an empty item list": _set(("instances", 0, "items"), []),
    "a 3D item in 2D": _set(("instances", 0, "items", 0), [1, 2, 3]),
    "a 1D item": _set(("instances", 0, "items", 0), [1]),
    "a side 0": _set(("instances", 0, "items", 0), [0, 2]),
    "a negative side": _set(("instances", 0, "items", 0), [-1, 2]),
    "a fractional side": _set(("instances", 0, "items", 0), [2.5, 2]),
    "a side above the largest": _set(("instances", 0, "items", 0), [MAX_ITEM_SIDE + 1, 2]),
    "a side as a string": _set(("instances", 0, "items", 0), ["3", 2]),
    "a side true": _set(("instances", 0, "items", 0), [True, 2]),
    "an id true": _set(("instances", 0, "id"), True),
    "an id null": _set(("instances", 0, "id"), None),
    "an id list": _set(("instances", 0, "id"), ["i0"]),
}

#: (what, file): accepted by both
ACCEPTED = {
    "no problem field (an older file)": _set(("problem",), _DELETE),
    "no ids": _set(("instances", 0, "id"), _DELETE),
    "an integer id": _set(("instances", 0, "id"), 7),
    "a side written 4.0": _set(("instances", 0, "items", 0), [4.0, 5]),
    "the largest side": _set(("instances", 0, "items", 0), [MAX_ITEM_SIDE, 1]),
    "a key of another tool": {**GOOD, "comment": "made by hand"},
    "3D": {"format": INSTANCES_FORMAT, "dim": 3, "instances": [{"items": [[1, 2, 3]]}, {"items": [[2, 2, 2], [1, 1, 1]]}]},
}

#: (what, file): valid for the schema, refused by load_instances: what a JSON Schema cannot say (its description)
BEYOND_THE_SCHEMA = {
    "two instances with one id": {**GOOD, "instances": [GOOD["instances"][0]] * 2},
    "ids 7 and '7'": {**GOOD, "instances": [{"id": 7, "items": [[1, 1]]}, {"id": "7", "items": [[1, 1]]}]},
    "an id written 1.0": _set(("instances", 0, "id"), 1.0),
}


@pytest.mark.parametrize("what", sorted(MALFORMED))
def test_schema_and_loader_refuse_the_same_malformed_files(what, tmp_path):
    assert not VALIDATOR.is_valid(MALFORMED[what]) and not _loads(tmp_path, MALFORMED[what])


@pytest.mark.parametrize("what", sorted(ACCEPTED))
def test_schema_and_loader_accept_the_same_files(what, tmp_path):
    assert VALIDATOR.is_valid(ACCEPTED[what]) and _loads(tmp_path, ACCEPTED[what])


@pytest.mark.parametrize("what", sorted(BEYOND_THE_SCHEMA))
def test_the_loader_checks_what_the_schema_cannot(what, tmp_path):
    assert VALIDATOR.is_valid(BEYOND_THE_SCHEMA[what]) and not _loads(tmp_path, BEYOND_THE_SCHEMA[what])


def test_a_key_twice_is_refused_by_the_loader_alone(tmp_path):
    path = tmp_path / "inst.json"
    path.write_text('{"format": "sb3-r2/instances@1", "dim": 2, "dim": 3, "instances": [{"items": [[1, 2]]}]}')
    with pytest.raises(InstanceFileError, match="holds the key 'dim' twice"):
        load_instances(path)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    dim=st.sampled_from([2, 3]),
    sides=st.lists(st.lists(st.integers(1, MAX_ITEM_SIDE), min_size=1, max_size=12), min_size=1, max_size=4),
)
def test_every_file_save_instances_writes_is_valid(tmp_path, dim, sides):
    items = [np.resize(np.asarray(s, np.int64), (max(1, len(s) // dim), dim)) for s in sides]
    path = tmp_path / "written.json"
    save_instances(path, InstanceSet(dim, items))
    assert list(VALIDATOR.iter_errors(json.loads(path.read_text()))) == []
    assert [x.tolist() for x in load_instances(path).items] == [x.tolist() for x in items]

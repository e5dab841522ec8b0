"""The ``"generator"`` header of an instances file: written and read back as it was, absent in older files (read as
cut), and one clear line when it is malformed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sb3_r2.envs import InstanceFileError, InstanceSet, load_instances, save_instances
from sb3_r2.envs.generator import generator_header
from sb3_r2.envs.instances import INSTANCES_FORMAT, MAX_ITEM_SIDE
from sb3_r2.experiments.benchmark import test_set as benchmark_set

ITEMS = [np.array([[2, 3], [4, 5]]), np.array([[1, 1]])]


@pytest.mark.parametrize(
    "header",
    [generator_header("cut", 30), generator_header("uniform", edge_min=2, edge_max=15), generator_header("mixed", 10, 1, 9)],
)
def test_header_round_trips(tmp_path, header):
    path = tmp_path / "i.json"
    save_instances(path, InstanceSet(2, ITEMS, generator=header))
    back = load_instances(path)
    assert back.generator == header
    assert [x.tolist() for x in back.items] == [x.tolist() for x in ITEMS]
    save_instances(tmp_path / "again.json", back)
    assert json.loads((tmp_path / "again.json").read_text()) == json.loads(path.read_text())


def test_a_file_without_the_header_reads_as_cut(tmp_path):
    path = tmp_path / "old.json"
    path.write_text(json.dumps({"format": INSTANCES_FORMAT, "dim": 2, "instances": [{"id": "a", "items": [[1, 2]]}]}))
    assert load_instances(path).generator == {"name": "cut"}
    # an InstanceSet of unknown family writes no header, as before the field existed
    save_instances(tmp_path / "plain.json", InstanceSet(2, ITEMS))
    assert "generator" not in json.loads((tmp_path / "plain.json").read_text())


@pytest.mark.parametrize(
    "header, needle",
    [
        ("uniform", "expected an object whose name is one of cut, uniform, mixed"),
        ({"name": "gaussian"}, "expected an object whose name"),
        ({"name": "uniform", "edge_min": 0, "edge_max": 3}, "its edge_min is 0"),
        ({"name": "uniform", "edge_min": 2, "edge_max": MAX_ITEM_SIDE + 1}, "its edge_max is"),
        ({"name": "uniform", "edge_min": 9, "edge_max": 3}, "edge_min 9 is above its edge_max 3"),
        ({"name": "cut", "side": True}, "its side is True"),
        ({"name": "mixed", "side": 2.5}, "its side is 2.5"),
    ],
)
def test_a_malformed_header_is_one_line(tmp_path, header, needle):
    path = tmp_path / "bad.json"
    doc = {"format": INSTANCES_FORMAT, "dim": 2, "generator": header, "instances": [{"id": "a", "items": [[1, 2]]}]}
    path.write_text(json.dumps(doc))
    with pytest.raises(InstanceFileError) as e:
        load_instances(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: generator: ") and needle in msg and "\n" not in msg, msg


def test_benchmark_sets_record_their_family_and_refuse_another(tmp_path):
    uniform = generator_header("uniform", edge_min=2, edge_max=15)
    inst = benchmark_set(str(tmp_path), 3, 5, 2, 0, 30, uniform)
    assert inst.generator == uniform and all(x.min() >= 2 and x.max() <= 15 for x in inst.items)
    again = benchmark_set(str(tmp_path), 3, 5, 2, 0, 30, uniform)  # read back, the same set
    assert all(np.array_equal(a, b) for a, b in zip(inst.items, again.items))
    with pytest.raises(ValueError, match="holds instances of generator"):
        benchmark_set(str(tmp_path), 3, 5, 2, 0, 30)  # the cut set of these settings is another
    cut = benchmark_set(str(tmp_path / "cut"), 2, 6, 2, 0, 30)
    assert cut.generator == {"name": "cut", "side": 30}
    assert all(int(np.prod(x, axis=1).sum()) == 900 for x in cut.items)
    with pytest.raises(ValueError, match="holds instances of generator"):
        benchmark_set(str(tmp_path / "cut"), 2, 6, 2, 0, 10)  # another side

"""``benchmarks/cli_golden.py``: the recorded command outputs of a refactor's check, their masks and their comparison."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "cli_golden.py"
pytestmark = pytest.mark.skipif(not SCRIPT.exists(), reason="benchmarks/ is not installed with the package")


@pytest.fixture(scope="module")
def golden():
    spec = importlib.util.spec_from_file_location("cli_golden", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["cli_golden"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(
    ("raw", "masked"),
    [
        (b'{"seconds": 0.3147992600006546, "reward": 1.0}', b'{"seconds": <T>, "reward": 1.0}'),
        (b"optimal 50%, 0.081 s per instance; wrote /tmp/x/a.json", b"optimal 50%, <T> s per instance; wrote <TMP>/a.json"),
        (b'"seconds": 1.5e-05', b'"seconds": <T>'),
        (b"reward 0.9762 (\xc2\xb1 0.0238)", b"reward 0.9762 (\xc2\xb1 0.0238)"),
    ],
)
def test_mask_hides_times_and_the_temporary_folder_only(golden, raw, masked):
    assert golden.mask(raw, "/tmp/x") == masked


def test_every_command_has_a_unique_name_and_the_sets_come_first(golden):
    names = [n for n, _ in golden.COMMANDS]
    assert len(names) == len(set(names))
    assert [n for n in names if n.startswith("gen-")] == names[: len(golden.GENERATE)]


def test_a_recording_compares_equal_to_itself_and_a_change_is_found(golden, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    golden.record(a, ["err-m-puct", "2d-lego"])
    golden.record(b, ["err-m-puct", "2d-lego"])
    assert (a / "err-m-puct" / "rc").read_text() == "2\n"
    assert (a / "err-m-puct" / "stderr").read_bytes().count(b"\n") == 1  # one line
    assert (a / "2d-lego" / "files" / "2d-lego.json").exists()
    assert b"<T> s per instance" in (a / "2d-lego" / "stdout").read_bytes()
    assert golden.differences(a, b) == []
    (b / "2d-lego" / "files" / "2d-lego.json").write_bytes(b"{}")
    (b / "err-m-puct" / "extra").write_text("x")
    assert golden.differences(a, b) == ["2d-lego/files/2d-lego.json", f"err-m-puct/extra (only in {b / 'err-m-puct'})"]
    with pytest.raises(SystemExit, match="exists"):
        golden.record(a, ["2d-lego"])

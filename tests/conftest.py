"""Fixtures shared by the command-line tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from sb3_r2.baselines import runner
from sb3_r2.experiments import cli


@pytest.fixture
def instances_file(tmp_path):
    """Three 2D instances of five items (test_cli.py has its own)."""
    path = tmp_path / "inst.json"
    assert cli.main(["generate", "--dim", "2", "--n-items", "5", "--count", "3", "--seed", "2", "--out", str(path)]) == 0
    return path


@pytest.fixture
def solve_calls(monkeypatch) -> list[str]:
    """The instances ``solve`` starts solving (a spy on ``runner._solve_one``)."""
    calls, real = [], runner._solve_one

    def spy(method, dim, opts, iid, items):
        calls.append(iid)
        return real(method, dim, opts, iid, items)

    monkeypatch.setattr(runner, "_solve_one", spy)
    return calls


@pytest.fixture
def one_line_error(capsys) -> Callable[..., str]:
    """``check(*needles)``: stderr so far is one ``sb3-r2 CMD: error: ...`` line holding every needle."""

    def check(*needles: str) -> str:
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and err.startswith("sb3-r2 ") and ": error: " in err and "Traceback" not in err, err
        for needle in needles:
            assert needle in err, err
        return err

    return check

"""Progress of one long ``ep`` or ``lego`` solve: a tqdm bar on a terminal, as before, and one whole line every
``PROGRESS_EVERY_S`` seconds when stderr is a file or a pipe (where a bar showed nothing, or one long line of carriage
returns), so a 4000-item instance in a batch job says how far it is (:mod:`sb3_r2.common.progress`)."""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest

from sb3_r2.baselines import SolveOptions, lego
from sb3_r2.baselines import extreme_points as xp
from sb3_r2.common import progress
from sb3_r2.envs.generator import check_generator, generate_set
from sb3_r2.experiments.cli import main


def _items(dim: int, n: int) -> np.ndarray:
    return generate_set(check_generator("cut", dim, n, 10, None, None), dim, n, 1, np.random.default_rng(0))[0]


@pytest.fixture
def small_threshold(monkeypatch):
    """Progress from 1 item, so that small instances stand for the large ones."""
    monkeypatch.setattr(xp, "PROGRESS_MIN_ITEMS", 1)
    monkeypatch.setattr(lego, "PROGRESS_MIN_ITEMS", 1)


LINE = re.compile(r"^(ep start \d+/\d+|lego): (\d+)/(\d+) items, \d+ s$")


def _lines(err: str) -> list[re.Match]:
    assert "\r" not in err, err  # whole lines only
    lines = [LINE.match(line) for line in err.splitlines()]
    assert all(lines), err
    return lines


@pytest.mark.parametrize("dim", [2, 3])
def test_off_a_terminal_ep_prints_whole_lines_of_its_starts_and_lego_floor(monkeypatch, capsys, small_threshold, dim):
    monkeypatch.setattr(progress, "PROGRESS_EVERY_S", 0.0)  # a line at every item
    items = _items(dim, 12)
    xp.solve(items, dim, SolveOptions(starts=2))
    lines = _lines(capsys.readouterr().err)
    descs = [m[1] for m in lines]
    assert descs[0] == "ep start 1/2" and "ep start 2/2" in descs and descs[-1] == "lego"
    for desc in ("ep start 1/2", "ep start 2/2", "lego"):
        counts = [int(m[2]) for m in lines if m[1] == desc]
        assert counts[-1] == 12 and counts == sorted(counts), (desc, counts)  # up to the last item
    assert all(int(m[3]) == 12 for m in lines)


def test_a_solve_shorter_than_the_interval_prints_nothing(capsys, small_threshold):
    xp.solve(_items(2, 12), 2, SolveOptions(starts=2))
    lego.solve(_items(2, 12), 2, SolveOptions())
    assert capsys.readouterr().err == ""


def test_on_a_terminal_small_instances_show_no_bar(monkeypatch, capsys):
    monkeypatch.setattr(progress, "PROGRESS_EVERY_S", 0.0)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    xp.solve(_items(3, 12), 3, SolveOptions())
    lego.solve(_items(3, 12), 3, SolveOptions())
    assert capsys.readouterr().err == ""


def test_off_a_terminal_a_long_solve_of_any_size_prints_lines(monkeypatch, capsys):
    # a few hundred items can take minutes (lego is about n^3.5), so the lines do not wait for PROGRESS_MIN_ITEMS
    monkeypatch.setattr(progress, "PROGRESS_EVERY_S", 0.0)
    lego.solve(_items(3, 12), 3, SolveOptions())
    lines = _lines(capsys.readouterr().err)
    assert lines and lines[-1][1] == "lego" and int(lines[-1][2]) == 12


@pytest.mark.parametrize(
    ("n_items", "extra", "time_limit", "has_floor"),
    [
        (12, {}, None, True),
        (12, {"lego": False}, None, False),
        (40, {}, None, False),  # above the (patched) size: no floor without a time limit
        (40, {"lego": True}, None, True),  # asked for
        (40, {}, 60.0, True),  # within a time limit the floor keeps its share
    ],
)
def test_no_lego_floor_for_large_instances_without_a_time_limit(monkeypatch, n_items, extra, time_limit, has_floor):
    monkeypatch.setattr(xp, "LEGO_FLOOR_MAX_ITEMS", 20)
    calls = []
    real = xp.lego_pack
    monkeypatch.setattr(xp, "lego_pack", lambda *a, **k: calls.append(1) or real(*a, **k))
    res = xp.solve(_items(2, n_items), 2, SolveOptions(time_limit=time_limit, extra=extra))
    assert bool(calls) is has_floor
    assert res.extra.get("lego_skipped", False) is (n_items > 20 and not extra and time_limit is None)


def test_on_a_terminal_it_is_the_bar_as_before(monkeypatch, capsys, small_threshold):
    monkeypatch.setattr(progress, "PROGRESS_EVERY_S", 0.0)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    xp.solve(_items(2, 12), 2, SolveOptions(starts=1))
    err = capsys.readouterr().err
    assert "\r" in err and "ep start 1/1" in err and "/12 [" in err and "lego" in err
    assert not any(LINE.match(line) for line in err.replace("\r", "\n").splitlines())


def test_asked_for_it_is_a_bar_wherever_stderr_goes(capsys):
    xp.solve(_items(2, 12), 2, SolveOptions(extra={"progress": True}))
    assert "/12 [" in capsys.readouterr().err
    xp.solve(_items(2, 12), 2, SolveOptions(extra={"progress": False}))
    lego.solve(_items(2, 12), 2, SolveOptions(extra={"progress": False}))
    assert capsys.readouterr().err == ""


def test_solve_lego_off_a_terminal_says_how_far_it_is(tmp_path, monkeypatch, capsys, small_threshold):
    """``sb3-r2 solve`` on one instance (no instance bar): the lego lines are its progress; the packing is as before."""
    monkeypatch.setattr(progress, "PROGRESS_EVERY_S", 0.0)
    inst = str(tmp_path / "one.json")
    assert main(["generate", "--dim", "3", "--n-items", "9", "--count", "1", "--out", inst]) == 0
    capsys.readouterr()
    assert main(["solve", "--method", "lego", "--instances", inst, "--out", str(tmp_path / "o.json")]) == 0
    captured = capsys.readouterr()
    counts = [int(m[2]) for m in _lines(captured.err) if m[3] == "9"]  # not the untimed 2-item warm-up's
    assert counts == list(range(1, 10)) + [9]  # a line per item at interval 0, then the closing line
    assert "wrote" in captured.out


def test_lego_solve_is_lego_pack():
    items = _items(3, 15)
    res = lego.solve(items, 3, SolveOptions(support=False))
    pos, size = lego.lego_pack(items, 3, support=False)
    assert np.array_equal(res.positions, pos) and np.array_equal(res.sizes, size)

"""Temporary files that a kill during a save left beside a file are removed by the next save of that file; those
of a live process (another save in progress) and the user's own files stay."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from sb3_r2.common.files import atomic_path, atomic_write, remove_stale_temps, write_json_atomic


def dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.mark.parametrize("name", ["m.zip", "progress.json", "d.replay.npz"])
@pytest.mark.parametrize("how", ["atomic_path", "atomic_write", "json"])
def test_the_next_save_removes_what_a_killed_save_left(tmp_path, name, how):
    suffix = os.path.splitext(name)[1]
    stale = tmp_path / f".{name}.{dead_pid()}.0123abcd.tmp{suffix}"
    live = tmp_path / f".{name}.{os.getppid()}.0123abcd.tmp{suffix}"  # a live process: a write in progress
    other = tmp_path / f".other{suffix}.{dead_pid()}.0123abcd.tmp{suffix}"  # another file's
    mine = tmp_path / f".{name}.notes"
    for p in (stale, live, other, mine):
        p.write_bytes(b"x")
    target = tmp_path / name
    if how == "atomic_path":
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"new")
    elif how == "atomic_write":
        atomic_write(target, lambda f: f.write(b"new"))
    else:
        write_json_atomic(target, {"a": 1})
    assert target.exists() and not stale.exists()
    assert live.exists() and other.exists() and mine.exists()


def test_remove_stale_temps_reports_what_it_removed(tmp_path):
    stale = tmp_path / f".m.zip.{dead_pid()}.0123abcd.tmp.zip"
    stale.write_bytes(b"x")
    assert remove_stale_temps(str(tmp_path / "m.zip")) == [str(stale)]
    assert remove_stale_temps(str(tmp_path / "m.zip")) == []

"""The routes of ``--simulations`` and ``--rollout-mix`` written in ``sb3_r2/search/__init__.py``'s docstring: each
step names a file that exists and holds the names the step gives, each route is at most five files long, and it
never comes back to a folder it left."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import sb3_r2
import sb3_r2.envs
import sb3_r2.search

ROOT = Path(sb3_r2.__file__).parent
MAX_FILES = 5


def routes(doc: str) -> dict[str, list[tuple[str, list[str]]]]:
    """``{flag: [(file, [names the step gives in double backquotes]), ...]}`` from the docstring's numbered lists."""
    out: dict[str, list[tuple[str, list[str]]]] = {}
    flag = None
    for block in re.split(r"\n(?=\S)", doc):
        head = re.fullmatch(r"``(--[a-z-]+)``", block.strip())
        if head:
            flag = head.group(1)
            out[flag] = []
            continue
        step = re.match(r"\d+\. ``([\w/]+\.py)``:(.*)", block, re.S)
        if step and flag is not None:
            out[flag].append((step.group(1), re.findall(r"(?<!`)``([^`]+)``", step.group(2))))
    return out


def _identifiers(name: str) -> list[str]:
    return [w for w in re.findall(r"[A-Za-z_]\w*", name) if len(w) > 2]


def _source(rel: str) -> str:
    path = ROOT.parent / rel
    if not path.exists() and rel.startswith("sb3_r2/envs/"):
        path = Path(sb3_r2.envs.__file__).parent / rel.removeprefix("sb3_r2/envs/")
    return path.read_text(encoding="utf-8")


ROUTES = routes(sb3_r2.search.__doc__)


def test_both_routes_are_written():
    assert set(ROUTES) == {"--simulations", "--rollout-mix"}
    assert all(ROUTES.values())


@pytest.mark.parametrize("flag", sorted(ROUTES))
def test_each_step_names_a_file_that_holds_its_names(flag):
    for rel, names in ROUTES[flag]:
        text = _source(rel)
        missing = [w for name in names if not name.endswith(".py") for w in _identifiers(name) if w not in text]
        assert missing == [], f"{rel} lacks {missing}"


@pytest.mark.parametrize("flag", sorted(ROUTES))
def test_a_route_starts_at_the_command_is_short_and_never_goes_back(flag):
    files = [rel for rel, _ in ROUTES[flag]]
    assert files[0] == "sb3_r2/experiments/cli.py"
    assert f"--{flag.removeprefix('--')}" in _source(files[0])
    assert len(files) == len(set(files)) <= MAX_FILES
    folders = [str(Path(f).parent) for f in files]
    left: set[str] = set()
    for before, now in zip(folders, folders[1:]):
        if now != before:
            left.add(before)
            assert now not in left, f"{flag} comes back to {now}"


def test_the_route_parser_reads_a_route():
    doc = "Intro.\n\n``--x``\n\n1. ``a/b.py``: ``f(y)`` -> ``Z.w``\n   more ``q``.\n2. ``c/d.py``: ``g``.\n"
    assert routes(doc) == {"--x": [("a/b.py", ["f(y)", "Z.w", "q"]), ("c/d.py", ["g"])]}

"""Instance and solution files (JSON), validated with one clear error line per problem.

Formats (other tools read them, so the shapes are fixed)::

    {"format": "sb3-r2/instances@1", "dim": 2, "instances": [{"id": "i0", "items": [[w, h], ...]}]}
    {"format": "sb3-r2/solutions@1", "dim": 2, "solver": "lego",
     "solutions": [{"id": "i0", "placements": [{"item": 0, "position": [x, y], "size": [sx, sy]}],
                    "reward": 0.93, "seconds": 0.01}]}
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "INSTANCES_FORMAT",
    "SOLUTIONS_FORMAT",
    "InstanceFileError",
    "InstanceSet",
    "Solution",
    "append_solution",
    "load_appended_solutions",
    "load_instances",
    "load_solutions",
    "parse_items",
    "save_instances",
    "save_solutions",
    "solution_record",
]

INSTANCES_FORMAT = "sb3-r2/instances@1"
SOLUTIONS_FORMAT = "sb3-r2/solutions@1"


class InstanceFileError(ValueError):
    """A malformed instance or solution file; the message names the file, the instance and the problem."""


@dataclass
class InstanceSet:
    """A list of instances of one dimension.

    :param dim: 2 or 3.
    :param items: one ``(N_i, dim)`` int64 array per instance.
    :param ids: one id per instance.
    """

    dim: int
    items: list[np.ndarray]
    ids: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.ids:
            self.ids = [f"i{k}" for k in range(len(self.items))]
        if len(self.ids) != len(self.items):
            raise ValueError("ids and items differ in length")

    def __len__(self) -> int:
        return len(self.items)

    @property
    def max_items(self) -> int:
        return max(len(x) for x in self.items)


@dataclass
class Solution:
    """One packing: ``positions`` and rotated ``sizes`` are ``(N, dim)``, row ``i`` for item ``i``."""

    id: str
    positions: np.ndarray
    sizes: np.ndarray
    reward: float
    seconds: float
    extra: dict[str, Any] = field(default_factory=dict)


def _fail(path: str | os.PathLike | None, where: str, problem: str) -> InstanceFileError:
    name = str(path) if path is not None else "<input>"
    return InstanceFileError(f"{name}: {where}: {problem}" if where else f"{name}: {problem}")


def parse_items(raw: Any, dim: int, *, path: str | os.PathLike | None = None, where: str = "items") -> np.ndarray:
    """Validate one item list (a list of ``dim``-long lists of positive integers).

    :return: items, shape ``(N, dim)`` int64.
    :raises InstanceFileError: naming ``path`` and ``where``.
    """
    if not isinstance(raw, (list, tuple, np.ndarray)) or len(raw) == 0:
        raise _fail(path, where, "the item list is empty or not a list")
    for k, it in enumerate(raw):
        if not isinstance(it, (list, tuple, np.ndarray)) or len(it) != dim:
            raise _fail(path, where, f"item {k} is {it!r}, expected a list of {dim} sizes")
        for v in it:
            if isinstance(v, bool) or not isinstance(v, (int, np.integer, float, np.floating)) or int(v) != v:
                raise _fail(path, where, f"item {k} has a non-integer size {v!r}")
            if v <= 0:
                raise _fail(path, where, f"item {k} has a non-positive size {v!r}")
    return np.asarray(raw, dtype=np.int64).reshape(-1, dim)


def _read_json(path: str | os.PathLike, fmt: str) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except OSError as e:
        raise _fail(path, "", f"cannot read file ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise _fail(path, "", f"not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise _fail(path, "", "top level must be a JSON object")
    if data.get("format") != fmt:
        raise _fail(path, "", f"format tag is {data.get('format')!r}, expected {fmt!r}")
    if data.get("dim") not in (2, 3):
        raise _fail(path, "", f"dim is {data.get('dim')!r}, expected 2 or 3")
    return data


def load_instances(path: str | os.PathLike) -> InstanceSet:
    """Read and validate an instances file.

    :raises InstanceFileError: on any malformed input, naming file, instance and problem.
    """
    data = _read_json(path, INSTANCES_FORMAT)
    dim = int(data["dim"])
    raw = data.get("instances")
    if not isinstance(raw, list) or not raw:
        raise _fail(path, "", "'instances' must be a non-empty list")
    ids, items = [], []
    for k, inst in enumerate(raw):
        if not isinstance(inst, dict):
            raise _fail(path, f"instance {k}", "not a JSON object")
        iid = str(inst.get("id", f"i{k}"))
        items.append(parse_items(inst.get("items"), dim, path=path, where=f"instance {iid!r}"))
        ids.append(iid)
    if len(set(ids)) != len(ids):
        raise _fail(path, "", "instance ids are not unique")
    return InstanceSet(dim=dim, items=items, ids=ids)


def save_instances(path: str | os.PathLike, instances: InstanceSet) -> None:
    """Write an instances file."""
    data = {
        "format": INSTANCES_FORMAT,
        "dim": instances.dim,
        "instances": [{"id": i, "items": np.asarray(x).tolist()} for i, x in zip(instances.ids, instances.items)],
    }
    write_json_atomic(path, data)


def write_json_atomic(path: str | os.PathLike, data: dict[str, Any], *, indent: int | None = None) -> None:
    """Write ``data`` as JSON to ``path`` through a temporary file, so a reader never sees half a file."""
    d = os.path.dirname(os.fspath(path))
    if d:
        os.makedirs(d, exist_ok=True)
    tmp = f"{os.fspath(path)}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=indent)
    os.replace(tmp, path)  # never leave a half-written file behind


def solution_record(s: Solution) -> dict[str, Any]:
    """One entry of a solutions file's ``"solutions"`` list."""
    placements = [
        {"item": i, "position": np.asarray(s.positions[i]).tolist(), "size": np.asarray(s.sizes[i]).tolist()}
        for i in range(len(s.positions))
    ]
    return {"id": s.id, "placements": placements, "reward": float(s.reward), "seconds": float(s.seconds), **s.extra}


def save_solutions(path: str | os.PathLike, dim: int, solver: str, solutions: list[Solution]) -> None:
    """Write a solutions file."""
    out = [solution_record(s) for s in solutions]
    write_json_atomic(path, {"format": SOLUTIONS_FORMAT, "dim": dim, "solver": solver, "solutions": out})


def append_solution(path: str | os.PathLike, s: Solution) -> None:
    """Append ``s`` as one JSON line to ``path`` and flush it to disk, so that a run killed at any moment keeps
    every instance finished before (:func:`load_appended_solutions` reads them back)."""
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(solution_record(s)) + "\n")
        f.flush()
        os.fsync(f.fileno())


def load_appended_solutions(path: str | os.PathLike, dim: int) -> list[Solution]:
    """The solutions :func:`append_solution` wrote to ``path`` (none when it does not exist). A last line cut off
    by a kill mid-write is dropped (its instance is solved again) and cut from the file, so the next append
    starts a fresh line; a malformed line before it is an error.

    :raises InstanceFileError: on a malformed line that is not the last.
    """
    if not os.path.exists(path):
        return []
    with open(path, "rb") as f:
        data = f.read()
    lines = data.split(b"\n")
    sols, good = [], 0
    for k, line in enumerate(lines):
        last = k == len(lines) - 1  # no newline after it: its write may have been interrupted
        if line.strip():
            try:
                rec = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                if last:
                    break
                raise _fail(path, f"line {k + 1}", "is not JSON") from None
            if last:
                break  # complete but without its newline: solved again rather than trusted
            sols.append(_parse_solution(rec, dim, k, path))
        good += len(line) + 1
    if good < len(data):
        with open(path, "r+b") as f:
            f.truncate(good)
    return sols


def _parse_solution(s: Any, dim: int, k: int, path: str | os.PathLike) -> Solution:
    sid = str(s.get("id", f"i{k}")) if isinstance(s, dict) else f"i{k}"
    where = f"solution {sid!r}"
    if not isinstance(s, dict) or not isinstance(s.get("placements"), list):
        raise _fail(path, where, "needs a 'placements' list")
    pl = s["placements"]
    n = len(pl)
    pos = np.zeros((n, dim), dtype=np.int64)
    siz = np.zeros((n, dim), dtype=np.int64)
    seen = set()
    for p in pl:
        try:
            i = int(p["item"])
            pos[i] = p["position"]
            siz[i] = p["size"]
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise _fail(path, where, f"bad placement {p!r} ({e})") from None
        if i in seen:
            raise _fail(path, where, f"item {i} placed twice")
        seen.add(i)
    extra = {k2: v for k2, v in s.items() if k2 not in ("id", "placements", "reward", "seconds")}
    return Solution(sid, pos, siz, float(s.get("reward", 0.0)), float(s.get("seconds", 0.0)), extra)


def load_solutions(path: str | os.PathLike) -> tuple[int, str, list[Solution]]:
    """Read a solutions file: ``(dim, solver, solutions)``.

    :raises InstanceFileError: on malformed input.
    """
    data = _read_json(path, SOLUTIONS_FORMAT)
    dim = int(data["dim"])
    raw = data.get("solutions")
    if not isinstance(raw, list):
        raise _fail(path, "", "'solutions' must be a list")
    sols = [_parse_solution(s, dim, k, path) for k, s in enumerate(raw)]
    return dim, str(data.get("solver", "")), sols

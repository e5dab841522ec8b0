"""Instance and solution files (JSON), validated with one clear error line per problem.

Formats (other tools read them, so the shapes are fixed)::

    {"format": "sb3-r2/instances@1", "problem": "binpack", "dim": 2, "instances": [{"id": "i0", "items": [[w, h], ...]}]}
    {"format": "sb3-r2/solutions@1", "problem": "binpack", "dim": 2, "solver": "lego",
     "solutions": [{"id": "i0", "placements": [{"item": 0, "position": [x, y], "size": [sx, sy]}],
                    "reward": 0.93, "seconds": 0.01}]}

An instances file may name the family its instances were drawn from (:mod:`sb3_r2.envs.generator`)::

    "generator": {"name": "uniform", "edge_min": 2, "edge_max": 15}    # or {"name": "cut", "side": 10}

and a file without it (as written before the field existed) reads as ``{"name": "cut"}``.

Every file carries a ``"problem"`` field, ``"binpack"`` here; a file without one (as written before the TSP
family existed) is a bin-packing file. TSP files (``"problem": "tsp"``) are read by :mod:`sb3_r2.envs.tsp.instances`,
and :func:`problem_of` tells the two apart.

A run in progress appends its solutions to a JSON-lines file (:mod:`sb3_r2.envs.partial_solutions`), one line
per instance (an entry of the ``"solutions"`` list); its first line names the run that writes it::

    {"format": "sb3-r2/partial-solutions@1", "run": {"method": "r2", "dim": 2, "options": {...}, "model_sha256": "..."}}

Item sides are positive integers of at most :data:`MAX_ITEM_SIDE`. Every number read is finite and every
number written is too (``NaN`` and ``Infinity`` are not JSON: other tools could not read the file).

The bin-packing instances format is also a JSON Schema (draft 2020-12), :data:`INSTANCES_SCHEMA`, that documents
every field for other tools; :func:`load_instances` checks what it says (with one-line errors of its own) and
what a schema cannot say (unique ids, no key twice in an object).
"""

from __future__ import annotations

import json
import math
import os
import reprlib
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_r2.common.files import file_kind, write_json_atomic

__all__ = [
    "INSTANCES_FORMAT",
    "INSTANCES_SCHEMA",
    "MAX_ITEM_SIDE",
    "PARTIAL_FORMAT",
    "SOLUTIONS_FORMAT",
    "InstanceFileError",
    "InstanceSet",
    "Solution",
    "load_instances",
    "load_solutions",
    "PROBLEMS",
    "parse_items",
    "problem_of",
    "save_instances",
    "save_solutions",
    "solution_record",
]

INSTANCES_FORMAT = "sb3-r2/instances@1"
SOLUTIONS_FORMAT = "sb3-r2/solutions@1"
PARTIAL_FORMAT = "sb3-r2/partial-solutions@1"
#: the JSON Schema of a bin-packing instances file (:data:`INSTANCES_FORMAT`), shipped with the package
INSTANCES_SCHEMA = Path(__file__).parent / "schemas" / "binpack-instances.schema.json"

#: Largest item side an instance file, the environment and the solvers accept. Far beyond any benchmark (side
#: 10 to 30), it keeps every quantity exact and in range: a 3D volume (at most 10**15) is exact in float64
#: (below 2**53), and coordinates, sums of sides and costs stay far from the int64 limit for any practical
#: item count; larger sides are more likely a unit mistake than a real instance.
MAX_ITEM_SIDE = 100_000

# error messages quote what they found, shortened: a malformed file can hold a huge or deeply nested value
_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxlist, _repr.maxdict, _repr.maxstring, _repr.maxother, _repr.maxlong = 3, 6, 4, 40, 40, 40


def _short(value: Any) -> str:
    try:
        return _repr.repr(value)
    except (RecursionError, ValueError):  # ValueError: an int beyond Python's digit limit for str()
        return f"<{type(value).__name__}>"


class InstanceFileError(ValueError):
    """A malformed instance or solution file; the message names the file, the instance and the problem."""


@dataclass
class InstanceSet:
    """A list of instances of one dimension.

    :param dim: 2 or 3.
    :param items: one ``(N_i, dim)`` int64 array per instance.
    :param ids: one id per instance.
    :param generator: the family the instances were drawn from
        (:func:`~sb3_r2.envs.generator.generator_header`), ``None`` where unknown (not written to the file then).
    """

    dim: int
    items: list[np.ndarray]
    ids: list[str] = field(default_factory=list)
    generator: dict[str, Any] | None = None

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
    """Validate one item list (a list of ``dim``-long lists of integers in ``[1, MAX_ITEM_SIDE]``).

    :return: items, shape ``(N, dim)`` int64.
    :raises InstanceFileError: naming ``path`` and ``where``.
    """
    if not isinstance(raw, (list, tuple, np.ndarray)) or len(raw) == 0:
        raise _fail(path, where, "the item list is empty or not a list")
    for k, it in enumerate(raw):
        if not isinstance(it, (list, tuple, np.ndarray)) or len(it) != dim:
            raise _fail(path, where, f"item {k} is {_short(it)}, expected a list of {dim} sizes")
        for v in it:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer, float, np.floating)):
                raise _fail(path, where, f"item {k} has a non-integer size {_short(v)}")
            if isinstance(v, (float, np.floating)) and not math.isfinite(v):  # int() of these raises, not a size
                raise _fail(path, where, f"item {k} has a non-finite size {_short(v)}")
            if int(v) != v:
                raise _fail(path, where, f"item {k} has a non-integer size {_short(v)}")
            if v <= 0:
                raise _fail(path, where, f"item {k} has a non-positive size {_short(v)}")
            if v > MAX_ITEM_SIDE:
                raise _fail(path, where, f"item {k} has a size {_short(v)} above the largest allowed, {MAX_ITEM_SIDE}")
    return np.asarray(raw, dtype=np.int64).reshape(-1, dim)


class _DuplicateKeyError(Exception):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``object_pairs_hook`` refusing a key twice in one object: ``json`` keeps the last silently, so a file
    holding two ``"items"`` would be read as one of them, without a word."""
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise _DuplicateKeyError(key)
            seen.add(key)
    return out


def _open_regular(path: str | os.PathLike):
    """Open ``path`` for reading as text, refusing anything but a regular file (symbolic links followed): reading
    ``/dev/zero`` never ends, and a FIFO blocks until someone writes to it.

    :raises InstanceFileError: one line naming the file.
    """
    try:
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode):
            raise _fail(path, "", f"not a regular file ({file_kind(mode)})")
        # O_NONBLOCK: were it swapped for a FIFO since the stat, the open would block; fstat then refuses it
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as e:
        raise _fail(path, "", f"cannot read file ({e.strerror or e})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise _fail(path, "", f"not a regular file ({file_kind(mode)})")
    if hasattr(os, "set_blocking"):
        os.set_blocking(fd, True)
    return open(fd, encoding="utf-8")


#: the problem families a file's ``"problem"`` field names (``"binpack"`` when it is absent)
PROBLEMS = ("binpack", "tsp")


def _load_json(path: str | os.PathLike) -> Any:
    with _open_regular(path) as f:
        try:
            data = json.load(f, object_pairs_hook=_unique_keys)
        except OSError as e:
            raise _fail(path, "", f"cannot read file ({e.strerror or e})") from None
        except MemoryError:
            raise _fail(path, "", "too large to read (out of memory)") from None
        except RecursionError:
            raise _fail(path, "", "not valid JSON (nested too deeply)") from None
        except _DuplicateKeyError as e:
            raise _fail(path, "", f"a JSON object holds the key {_short(e.key)} twice") from None
        except (ValueError, UnicodeDecodeError) as e:  # ValueError: JSONDecodeError, or an int of too many digits
            raise _fail(path, "", f"not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise _fail(path, "", "top level must be a JSON object")
    return data


def _problem(path: str | os.PathLike, data: dict[str, Any]) -> str:
    problem = data.get("problem", "binpack")
    if problem not in PROBLEMS:
        raise _fail(path, "", f"problem is {_short(problem)}, expected one of {', '.join(PROBLEMS)}")
    return problem


def problem_of(path: str | os.PathLike) -> str:
    """The ``"problem"`` of an instances or solutions file: ``"binpack"`` (also when the field is absent, as in
    the files written before TSP existed) or ``"tsp"``.

    :raises InstanceFileError: an unreadable file, or an unknown problem.
    """
    return _problem(path, _load_json(path))


def _read_json(path: str | os.PathLike, fmt: str, *, problem: str = "binpack") -> dict[str, Any]:
    data = _load_json(path)
    if data.get("format") != fmt:
        raise _fail(path, "", f"format tag is {_short(data.get('format'))}, expected {fmt!r}")
    got = _problem(path, data)
    if got != problem:
        kind = "instances" if fmt == INSTANCES_FORMAT else "solutions"
        raise _fail(path, "", f"holds {got} {kind}, expected {problem} (its 'problem' field)")
    if problem != "binpack":
        return data
    dim = data.get("dim")
    if isinstance(dim, bool) or dim not in (2, 3):
        raise _fail(path, "", f"dim is {_short(dim)}, expected 2 or 3")
    return data


#: the instance families a file's ``"generator"`` header names, and the integer fields each has
_GENERATOR_FIELDS = {"cut": ("side",), "uniform": ("edge_min", "edge_max"), "mixed": ("side", "edge_min", "edge_max")}


def _parse_generator(path: str | os.PathLike, raw: Any) -> dict[str, Any]:
    """The ``"generator"`` header, checked; ``{"name": "cut"}`` when absent (files written before it existed)."""
    if raw is None:
        return {"name": "cut"}
    if not isinstance(raw, dict) or raw.get("name") not in _GENERATOR_FIELDS:
        names = ", ".join(_GENERATOR_FIELDS)
        raise _fail(path, "generator", f"is {_short(raw)}, expected an object whose name is one of {names}")
    for key in _GENERATOR_FIELDS[raw["name"]]:
        v = raw.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_ITEM_SIDE):
            raise _fail(path, "generator", f"its {key} is {_short(v)}, expected an integer in [1, {MAX_ITEM_SIDE}]")
    lo, hi = raw.get("edge_min"), raw.get("edge_max")
    if lo is not None and hi is not None and lo > hi:
        raise _fail(path, "generator", f"its edge_min {lo} is above its edge_max {hi}")
    return dict(raw)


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
        iid = inst.get("id", f"i{k}")
        if isinstance(iid, bool) or not isinstance(iid, (str, int)):
            raise _fail(path, f"instance {k}", f"its id is {_short(iid)}, expected a string or an integer")
        iid = str(iid)
        items.append(parse_items(inst.get("items"), dim, path=path, where=f"instance {_short(iid)}"))
        ids.append(iid)
    if len(set(ids)) != len(ids):
        raise _fail(path, "", "instance ids are not unique")
    return InstanceSet(dim=dim, items=items, ids=ids, generator=_parse_generator(path, data.get("generator")))


def save_instances(path: str | os.PathLike, instances: InstanceSet) -> None:
    """Write an instances file (with its ``"generator"`` header when ``instances.generator`` is set)."""
    data = {
        "format": INSTANCES_FORMAT,
        "problem": "binpack",
        "dim": instances.dim,
        **({"generator": instances.generator} if instances.generator is not None else {}),
        "instances": [{"id": i, "items": np.asarray(x).tolist()} for i, x in zip(instances.ids, instances.items)],
    }
    write_json_atomic(path, data)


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
    data = {"format": SOLUTIONS_FORMAT, "problem": "binpack", "dim": dim, "solver": solver, "solutions": out}
    write_json_atomic(path, data)


def _parse_solution(s: Any, dim: int, k: int, path: str | os.PathLike) -> Solution:
    sid = str(s.get("id", f"i{k}")) if isinstance(s, dict) else f"i{k}"
    where = f"solution {_short(sid)}"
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
        except (KeyError, TypeError, ValueError, IndexError, OverflowError) as e:
            raise _fail(path, where, f"bad placement {_short(p)} ({_short(str(e))})") from None
        if i in seen:
            raise _fail(path, where, f"item {i} placed twice")
        seen.add(i)
    numbers = []
    for key in ("reward", "seconds"):
        v = s.get(key, 0.0)
        try:
            x = math.nan if isinstance(v, bool) or not isinstance(v, (int, float)) else float(v)
        except OverflowError:  # an int beyond float's range
            x = math.inf
        if not math.isfinite(x):
            raise _fail(path, where, f"its {key} is {_short(v)}, expected a finite number")
        numbers.append(x)
    extra = {k2: v for k2, v in s.items() if k2 not in ("id", "placements", "reward", "seconds")}
    return Solution(sid, pos, siz, numbers[0], numbers[1], extra)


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

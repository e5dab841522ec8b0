"""TSP instance and solution files (JSON), in the formats of issue 17::

    {"format": "sb3-r2/instances@1", "problem": "tsp", "instances": [{"id": "t0", "coords": [[x, y], ...]}]}
    {"format": "sb3-r2/solutions@1", "problem": "tsp", "solver": "2opt",
     "solutions": [{"id": "t0", "tour": [0, ...], "length": 3.83, "seconds": 0.1}]}

Reading refuses, in one line naming the file and the instance: fewer than 3 or more than
:data:`~sb3_r2.envs.tsp.tours.MAX_CITIES` cities, non-finite coordinates or ones beyond
:data:`~sb3_r2.envs.tsp.tours.MAX_COORDINATE`,
duplicate ids, tours that are not a permutation of the cities from city 0, and lengths that are not the tour's.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_r2.common.files import write_json_atomic
from sb3_r2.envs.instances import INSTANCES_FORMAT, SOLUTIONS_FORMAT, InstanceFileError, _fail, _read_json, _short
from sb3_r2.envs.tsp.tours import check_coords, check_tour, tour_length

__all__ = [
    "TSPInstanceSet",
    "TSPSolution",
    "load_tsp_instances",
    "load_tsp_solutions",
    "save_tsp_instances",
    "save_tsp_solutions",
]


@dataclass
class TSPInstanceSet:
    """TSP instances: one ``(n_i, 2)`` float64 coordinate array per instance, and their ids."""

    coords: list[np.ndarray]
    ids: list[str] = field(default_factory=list)
    problem: str = field(default="tsp", init=False)

    def __post_init__(self) -> None:
        if not self.ids:
            self.ids = [f"t{k}" for k in range(len(self.coords))]
        if len(self.ids) != len(self.coords):
            raise ValueError("ids and coords differ in length")
        if len(set(self.ids)) != len(self.ids):
            raise ValueError("instance ids are not unique")

    def __len__(self) -> int:
        return len(self.coords)

    @property
    def max_cities(self) -> int:
        return max(len(c) for c in self.coords)


@dataclass
class TSPSolution:
    """One tour (a permutation of the cities from city 0) and its length."""

    id: str
    tour: np.ndarray
    length: float
    seconds: float
    extra: dict[str, Any] = field(default_factory=dict)


def load_tsp_instances(path: str | os.PathLike) -> TSPInstanceSet:
    """Read and validate a TSP instances file.

    :raises InstanceFileError: one line naming the file, the instance and the problem.
    """
    data = _read_json(path, INSTANCES_FORMAT, problem="tsp")
    raw = data.get("instances")
    if not isinstance(raw, list) or not raw:
        raise _fail(path, "", "'instances' must be a non-empty list")
    ids, coords = [], []
    for k, inst in enumerate(raw):
        if not isinstance(inst, dict):
            raise _fail(path, f"instance {k}", "not a JSON object")
        iid = inst.get("id", f"t{k}")
        if isinstance(iid, bool) or not isinstance(iid, (str, int)):
            raise _fail(path, f"instance {k}", f"its id is {_short(iid)}, expected a string or an integer")
        iid = str(iid)
        try:
            coords.append(check_coords(inst.get("coords"), "coords"))
        except ValueError as e:
            raise _fail(path, f"instance {_short(iid)}", str(e)) from None
        ids.append(iid)
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise _fail(path, "", f"instance id {_short(dup)} appears twice (ids must be unique)")
    return TSPInstanceSet(coords, ids)


def save_tsp_instances(path: str | os.PathLike, instances: TSPInstanceSet) -> None:
    """Write a TSP instances file (atomically)."""
    data = {
        "format": INSTANCES_FORMAT,
        "problem": "tsp",
        "instances": [{"id": i, "coords": np.asarray(c).tolist()} for i, c in zip(instances.ids, instances.coords)],
    }
    write_json_atomic(path, data)


def tsp_solution_record(s: TSPSolution) -> dict[str, Any]:
    """One entry of a TSP solutions file's ``"solutions"`` list."""
    tour = [int(c) for c in s.tour]
    return {"id": s.id, "tour": tour, "length": float(s.length), "seconds": float(s.seconds), **s.extra}


def save_tsp_solutions(
    path: str | os.PathLike,
    solver: str,
    solutions: list[TSPSolution],
    instances: TSPInstanceSet | None = None,
    settings: dict[str, Any] | None = None,
) -> None:
    """Write a TSP solutions file; with ``instances``, every tour is checked and its length recomputed first;
    ``settings`` (the method's settings, defaults included) go into the header as ``"settings"``.

    :raises ValueError: a tour that is not a permutation of its instance's cities from 0, or a wrong length.
    """
    if instances is not None:
        by_id = dict(zip(instances.ids, instances.coords))
        for s in solutions:
            check_solution(s, by_id[s.id])
    out = [tsp_solution_record(s) for s in solutions]
    head: dict[str, Any] = {"format": SOLUTIONS_FORMAT, "problem": "tsp", "solver": solver}
    if settings is not None:
        head["settings"] = settings
    write_json_atomic(path, {**head, "solutions": out})


def check_solution(s: TSPSolution, coords: np.ndarray) -> None:
    """Refuse a tour that is not one of ``coords``' cities, or whose length is not the recomputed one.

    :raises ValueError: one line naming the solution.
    """
    errors = check_tour(s.tour, len(coords))
    if errors:
        raise ValueError(f"solution {s.id!r}: {errors[0]}")
    length = tour_length(coords, s.tour)
    if not math.isclose(length, s.length, rel_tol=1e-9, abs_tol=1e-9):
        raise ValueError(f"solution {s.id!r}: its length {s.length} is not the tour's, {length}")


def load_tsp_solutions(path: str | os.PathLike) -> tuple[str, list[TSPSolution]]:
    """Read a TSP solutions file: ``(solver, solutions)``; each tour's form is checked (a flat list of integers
    starting at 0 without repeats), its fit to an instance only by :func:`check_solution`.

    :raises InstanceFileError: on malformed input.
    """
    data = _read_json(path, SOLUTIONS_FORMAT, problem="tsp")
    raw = data.get("solutions")
    if not isinstance(raw, list):
        raise _fail(path, "", "'solutions' must be a list")
    return str(data.get("solver", "")), [parse_tsp_solution(s, k, path) for k, s in enumerate(raw)]


def parse_tsp_solution(s: Any, k: int, path: str | os.PathLike) -> TSPSolution:
    """One entry of a solutions file (or a line of a run's partial file, :mod:`sb3_r2.envs.partial_solutions`): its
    form checked (a flat list of integers starting at 0 without repeats, finite numbers), not its fit to an instance.

    :raises InstanceFileError: naming ``path`` and the solution.
    """
    sid = str(s.get("id", f"t{k}")) if isinstance(s, dict) else f"t{k}"
    where = f"solution {_short(sid)}"
    tour = s.get("tour") if isinstance(s, dict) else None
    if not isinstance(tour, list) or not all(isinstance(c, int) and not isinstance(c, bool) for c in tour):
        raise _fail(path, where, "needs a 'tour' list of city indices")
    errors = check_tour(tour, len(tour)) if tour else ["the tour is empty"]
    if errors:
        raise _fail(path, where, errors[0])
    nums = []
    for key in ("length", "seconds"):
        v = s.get(key, 0.0)
        x = math.nan if isinstance(v, bool) or not isinstance(v, (int, float)) else float(v)
        if not math.isfinite(x):
            raise _fail(path, where, f"its {key} is {_short(v)}, expected a finite number")
        nums.append(x)
    extra = {k2: v for k2, v in s.items() if k2 not in ("id", "tour", "length", "seconds")}
    return TSPSolution(sid, np.asarray(tour, np.int64), nums[0], nums[1], extra)


__all__ += ["InstanceFileError", "check_solution", "parse_tsp_solution", "tsp_solution_record"]

"""TSPLIB instances (Reinelt, "TSPLIB -- A Traveling Salesman Problem Library", ORSA Journal on Computing 3(4),
1991) as ``sb3-r2 solve --problem tsp`` inputs, and TSPLIB's own tour length for the gap to a published optimum.

Only symmetric Euclidean instances are read: ``TYPE : TSP`` (when given), ``EDGE_WEIGHT_TYPE : EUC_2D``, a
``DIMENSION`` and a ``NODE_COORD_SECTION`` of ``DIMENSION`` lines ``i x y`` (each node ``1 .. DIMENSION`` once),
optionally closed by ``EOF``. Anything else (``GEO``, ``ATT``, ``EXPLICIT`` weights, other sections, other problem
types) is refused in one line naming the file, and the line where it applies. Numbers are parsed with ``int`` and
``float``, nothing is evaluated.

The solvers see the instance scaled into the unit square (:func:`scale_to_unit`: one factor for both axes, so every
tour keeps its rank), as the generated instances and the shipped models are; the gap to the optimum is measured in
TSPLIB's metric on the original coordinates (:func:`tsplib_length`: ``nint`` of each Euclidean edge, as the
published optima are). A folder's (or a file's) ``optima.json`` (:data:`OPTIMA_FILE`, ``{"name": length}``) gives
the known optimal lengths.
"""

from __future__ import annotations

import json
import math
import os
import stat
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_r2.envs.instances import InstanceFileError, _fail, _short
from sb3_r2.envs.tsp import MAX_CITIES, MIN_CITIES, TSPInstanceSet, check_coords

__all__ = [
    "OPTIMA_FILE",
    "TSPLIBInstance",
    "TSPLIBSet",
    "is_tsplib_input",
    "load_tsplib",
    "read_optima",
    "read_tour",
    "read_tsplib",
    "scale_to_unit",
    "tsplib_length",
]

#: the file beside ``.tsp`` files that holds their known optimal tour lengths, ``{"berlin52": 7542, ...}``
OPTIMA_FILE = "optima.json"
#: largest ``.tsp`` or ``.tour`` file read (a 10,000-city file is about 0.3 MB): a larger one is not an instance
MAX_FILE_BYTES = 16 * 2**20
_SECTIONS = (
    "NODE_COORD_SECTION",
    "DEPOT_SECTION",
    "DEMAND_SECTION",
    "EDGE_DATA_SECTION",
    "FIXED_EDGES_SECTION",
    "DISPLAY_DATA_SECTION",
    "TOUR_SECTION",
    "EDGE_WEIGHT_SECTION",
)


@dataclass(frozen=True)
class TSPLIBInstance:
    """One TSPLIB instance: its ``name`` (the ``NAME`` field, else the file's stem), ``coords`` ``(n, 2)`` float64 as
    in the file (node ``i + 1`` is row ``i``), and the known ``optimum`` length when one is given."""

    name: str
    coords: np.ndarray
    optimum: int | None = None

    def unit_coords(self) -> np.ndarray:
        """The cities scaled into the unit square (:func:`scale_to_unit`)."""
        return scale_to_unit(self.coords)

    def describe(self, tour: Any) -> dict[str, Any]:
        """A solution's TSPLIB fields: ``tsplib_length`` (:func:`tsplib_length`), and with a known optimum ``optimum``
        and ``gap`` (``tsplib_length / optimum - 1``)."""
        length = tsplib_length(self.coords, tour)
        out: dict[str, Any] = {"tsplib_length": length}
        if self.optimum is not None:
            out["optimum"] = self.optimum
            out["gap"] = length / self.optimum - 1
        return out


@dataclass
class TSPLIBSet:
    """TSPLIB instances read together (:func:`load_tsplib`), in file-name order."""

    instances: list[TSPLIBInstance] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.instances)

    def instance_set(self) -> TSPInstanceSet:
        """The instances as the solvers read them: unit-square coordinates, ids the instances' names."""
        return TSPInstanceSet([t.unit_coords() for t in self.instances], [t.name for t in self.instances])

    def by_name(self) -> dict[str, TSPLIBInstance]:
        """The instances keyed by name (the ids of :meth:`instance_set`)."""
        return {t.name: t for t in self.instances}


def scale_to_unit(coords: np.ndarray) -> np.ndarray:
    """``coords`` translated to the origin and divided by their larger extent (one factor for both axes, so that
    every tour's length is the original's over that factor): the cities then lie in the unit square."""
    c = np.asarray(coords, dtype=np.float64)
    lo = c.min(axis=0)
    extent = float((c.max(axis=0) - lo).max())
    return (c - lo) / (extent if extent > 0 else 1.0)


def tsplib_length(coords: np.ndarray, tour: Any) -> int:
    """The closed tour's length in TSPLIB's ``EUC_2D`` metric: the sum over its edges of ``nint`` of the Euclidean
    distance on ``coords`` (``nint(x) = int(x + 0.5)``, TSPLIB's definition), the metric of the published optima."""
    t = np.asarray(tour, dtype=np.int64)
    c = np.asarray(coords, dtype=np.float64)
    d = c[t] - c[np.roll(t, -1)]
    return int(np.floor(np.sqrt((d * d).sum(axis=1)) + 0.5).astype(np.int64).sum())


def _read_lines(path: str | os.PathLike) -> list[str]:
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise _fail(path, "", "no such file") from None
    except OSError as e:
        raise _fail(path, "", f"cannot read file ({e.strerror or e})") from None
    if not stat.S_ISREG(mode):
        raise _fail(path, "", "not a regular file")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise _fail(path, "", f"cannot read file ({e.strerror or e})") from None
    if len(data) > MAX_FILE_BYTES:
        raise _fail(path, "", f"larger than {MAX_FILE_BYTES // 2**20} MB, not a TSPLIB file this reader takes")
    try:
        return data.decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise _fail(path, "", "not a text (ASCII) TSPLIB file") from None


def _keyword(line: str) -> tuple[str, str | None]:
    """``("KEY", "value")`` of a specification line ``KEY : value`` (``"KEY", None`` when it has no colon)."""
    if ":" in line:
        key, value = line.split(":", 1)
        return key.strip().upper(), value.strip()
    return line.strip().upper(), None


def _number(path: str | os.PathLike, k: int, text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise _fail(path, f"line {k + 1}", f"{what} is {_short(text)}, not a number") from None
    if not math.isfinite(v):
        raise _fail(path, f"line {k + 1}", f"{what} is {_short(text)}, not a finite number")
    return v


def _dimension(path: str | os.PathLike, k: int, value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise _fail(path, f"line {k + 1}", f"DIMENSION is {_short(value)}, not an integer") from None
    if not MIN_CITIES <= n <= MAX_CITIES:
        raise _fail(path, f"line {k + 1}", f"DIMENSION is {n}, expected {MIN_CITIES} to {MAX_CITIES} cities")
    return n


def read_tsplib(path: str | os.PathLike, optimum: int | None = None) -> TSPLIBInstance:
    """Read a TSPLIB ``EUC_2D`` instance (module docstring).

    :param optimum: its known optimal length, kept on the instance.
    :raises InstanceFileError: one line naming the file (and the line) and the problem.
    """
    lines = _read_lines(path)
    spec: dict[str, str] = {}
    coords: np.ndarray | None = None
    dim_line = 0
    k = 0
    while k < len(lines):
        line = lines[k].strip()
        if not line:
            k += 1
            continue
        key, value = _keyword(line)
        if key == "EOF":
            break
        if key in _SECTIONS or key.endswith("_SECTION"):
            if key != "NODE_COORD_SECTION":
                raise _fail(path, f"line {k + 1}", f"has a {key}; only NODE_COORD_SECTION (EUC_2D coordinates) is read")
            _check_spec(path, spec)
            n = _dimension(path, dim_line, spec["DIMENSION"])
            coords, k = _node_coords(path, lines, k + 1, n)
            continue
        if value is None:
            raise _fail(path, f"line {k + 1}", f"{_short(line)} is neither 'KEYWORD : value' nor a section")
        if key in spec:
            raise _fail(path, f"line {k + 1}", f"{key} is given twice")
        spec[key] = value
        if key == "DIMENSION":
            dim_line = k
        k += 1
    if coords is None:
        _check_spec(path, spec)
        raise _fail(path, "", "has no NODE_COORD_SECTION")
    name = spec.get("NAME") or os.path.splitext(os.path.basename(os.fspath(path)))[0]
    try:
        coords = check_coords(coords, "coordinates")
    except ValueError as e:
        raise _fail(path, "", str(e)) from None
    return TSPLIBInstance(name, coords, optimum)


def _check_spec(path: str | os.PathLike, spec: dict[str, str]) -> None:
    kind = (spec.get("TYPE") or "TSP").upper()
    if kind != "TSP":
        raise _fail(path, "", f"TYPE is {_short(spec['TYPE'])}; only symmetric TSP instances (TYPE : TSP) are read")
    weights = spec.get("EDGE_WEIGHT_TYPE")
    if weights is None:
        raise _fail(path, "", "has no EDGE_WEIGHT_TYPE; only EUC_2D instances are read")
    if weights.upper() != "EUC_2D":
        raise _fail(path, "", f"EDGE_WEIGHT_TYPE is {_short(weights)}; only EUC_2D instances are read")
    if "DIMENSION" not in spec:
        raise _fail(path, "", "has no DIMENSION before its NODE_COORD_SECTION")


def _node_coords(path: str | os.PathLike, lines: list[str], k: int, n: int) -> tuple[np.ndarray, int]:
    """The ``n`` lines ``i x y`` from line ``k`` on: ``(coords, the index of the line after them)``."""
    coords = np.full((n, 2), np.nan)
    seen = np.zeros(n, dtype=bool)
    got = 0
    while got < n:
        if k >= len(lines):
            raise _fail(path, "NODE_COORD_SECTION", f"ends after {got} of DIMENSION = {n} nodes")
        parts = lines[k].split()
        if not parts:
            k += 1
            continue
        if parts[0].upper() == "EOF" or parts[0].upper().endswith("_SECTION"):
            raise _fail(path, f"line {k + 1}", f"NODE_COORD_SECTION ends after {got} of DIMENSION = {n} nodes")
        if len(parts) != 3:
            raise _fail(path, f"line {k + 1}", f"{_short(lines[k].strip())} is not 'node x y' (EUC_2D: two coordinates)")
        try:
            node = int(parts[0])
        except ValueError:
            raise _fail(path, f"line {k + 1}", f"node number {_short(parts[0])} is not an integer") from None
        if not 1 <= node <= n:
            raise _fail(path, f"line {k + 1}", f"node number {node} is not in 1 .. DIMENSION = {n}")
        if seen[node - 1]:
            raise _fail(path, f"line {k + 1}", f"node {node} appears twice")
        seen[node - 1] = True
        coords[node - 1] = [_number(path, k, parts[1], "x"), _number(path, k, parts[2], "y")]
        got += 1
        k += 1
    return coords, k


def read_tour(path: str | os.PathLike, n_cities: int | None = None) -> np.ndarray:
    """A TSPLIB tour file's ``TOUR_SECTION`` (nodes ``1 .. n`` ended by ``-1``), as 0-based city indices.

    :param n_cities: the instance's city count, checked against the tour.
    :raises InstanceFileError: one line, when it is not a tour (of ``n_cities`` cities).
    """
    lines = _read_lines(path)
    start = next((k for k, line in enumerate(lines) if _keyword(line)[0] == "TOUR_SECTION"), None)
    if start is None:
        raise _fail(path, "", "has no TOUR_SECTION")
    nodes: list[int] = []
    for k in range(start + 1, len(lines)):
        for part in lines[k].split():
            try:
                v = int(part)
            except ValueError:
                raise _fail(path, f"line {k + 1}", f"{_short(part)} is not a node number") from None
            if v == -1:
                break
            nodes.append(v - 1)
        else:
            continue
        break
    else:
        raise _fail(path, "TOUR_SECTION", "is not ended by -1")
    n = len(nodes) if n_cities is None else int(n_cities)
    if sorted(nodes) != list(range(n)):
        raise _fail(path, "TOUR_SECTION", f"is not a permutation of the nodes 1 .. {n}")
    return np.asarray(nodes, dtype=np.int64)


def read_optima(path: str | os.PathLike) -> dict[str, int]:
    """An :data:`OPTIMA_FILE`: ``{"name": length}``, each a positive integer (TSPLIB's lengths are integers).

    :raises InstanceFileError: one line, on anything else.
    """
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, ValueError) as e:
        raise _fail(path, "", f"cannot read it as JSON ({e})") from None
    if not isinstance(data, dict):
        raise _fail(path, "", 'expected a JSON object {"name": optimal length}')
    for name, v in data.items():
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise _fail(path, _short(name), f"the optimum is {_short(v)}, expected a positive integer")
    return dict(data)


def is_tsplib_input(path: str | os.PathLike) -> bool:
    """Whether ``path`` names TSPLIB input: a ``.tsp`` file, or a folder holding one."""
    p = os.fspath(path)
    if os.path.isdir(p):
        return any(f.lower().endswith(".tsp") for f in os.listdir(p))
    return p.lower().endswith(".tsp")


def load_tsplib(path: str | os.PathLike) -> TSPLIBSet:
    """The ``.tsp`` file ``path``, or every ``.tsp`` file of the folder ``path`` (by name), with the optima of the
    :data:`OPTIMA_FILE` beside them when there is one.

    :raises InstanceFileError: a malformed file (one line), a folder without ``.tsp`` files, or two with one name.
    """
    p = os.fspath(path)
    if os.path.isdir(p):
        files = sorted(os.path.join(p, f) for f in os.listdir(p) if f.lower().endswith(".tsp"))
        if not files:
            raise InstanceFileError(f"{p}: a folder without .tsp files")
        folder = p
    else:
        files, folder = [p], os.path.dirname(p) or "."
    optima_path = os.path.join(folder, OPTIMA_FILE)
    optima = read_optima(optima_path) if os.path.isfile(optima_path) else {}
    out: list[TSPLIBInstance] = []
    for f in files:
        inst = read_tsplib(f)
        out.append(TSPLIBInstance(inst.name, inst.coords, optima.get(inst.name)))
    names = [t.name for t in out]
    dup = next((x for x in names if names.count(x) > 1), None)
    if dup is not None:
        raise InstanceFileError(f"{p}: two files hold an instance named {dup!r} (its NAME)")
    return TSPLIBSet(out)

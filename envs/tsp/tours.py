"""Euclidean TSP instances and tours: generation, distances, tour checks and lengths.

A *tour* is a permutation of the cities ``0 .. n-1`` that starts at city 0; its length includes the edge back
from the last city to city 0. Every tour a solver returns goes through :func:`check_tour` and has its length
recomputed by :func:`tour_length` before it is written (:mod:`sb3_r2.baselines.tsp`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "MAX_CITIES",
    "MAX_COORDINATE",
    "MIN_CITIES",
    "CoordinateDistances",
    "check_coords",
    "check_tour",
    "distance_matrix",
    "generate_coords",
    "tour_length",
]

#: fewest cities of an instance (a tour of two cities has a single choice; the issue asks for at least 3)
MIN_CITIES = 3
#: Most cities an instance file, the environment and the solvers accept. The environment holds two ``(n, n)``
#: float64 distance tables (1.6 GB at this bound) and builds each observation in O(n**2); the heuristics read
#: distances from the coordinates (O(n) memory). Far beyond the benchmarks (20 to 100 cities).
MAX_CITIES = 10_000
#: Largest absolute coordinate accepted: squared differences (at most ``8 * MAX_COORDINATE**2``) and tour lengths
#: stay finite and far from overflow, so no feature or length becomes ``inf`` or ``NaN``; larger values are more
#: likely a unit mistake than a real instance.
MAX_COORDINATE = 1e12


def generate_coords(n_cities: int, rng: np.random.Generator) -> np.ndarray:
    """``n_cities`` cities drawn uniformly in the unit square (the instances of Kool et al. 2019, sec. 6).

    :return: ``(n_cities, 2)`` float64.
    """
    return rng.random((int(n_cities), 2))


def check_coords(raw: Any, where: str = "coords") -> np.ndarray:
    """Validate city coordinates: a list of ``[x, y]`` pairs of finite numbers of absolute value at most
    :data:`MAX_COORDINATE`, :data:`MIN_CITIES` to :data:`MAX_CITIES` of them.

    :return: ``(n, 2)`` float64.
    :raises ValueError: one line naming ``where`` and the problem.
    """
    if isinstance(raw, np.ndarray):
        arr = raw
    else:
        if not isinstance(raw, (list, tuple)):
            raise ValueError(f"{where}: expected a list of [x, y] pairs, got {type(raw).__name__}")
        _check_count(len(raw), where)  # before the per-city loop and the array
        for k, c in enumerate(raw):
            if not isinstance(c, (list, tuple, np.ndarray)) or len(c) != 2:
                raise ValueError(f"{where}: city {k} is {str(c)[:40]}, expected [x, y]")
            for v in c:
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                    raise ValueError(f"{where}: city {k} has a non-numeric coordinate {str(v)[:40]}")
        try:
            arr = np.asarray(raw, dtype=np.float64)
        except OverflowError:
            raise ValueError(f"{where}: a coordinate is out of the float range") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_:
        raise ValueError(f"{where}: expected an (n, 2) array of coordinates, got shape {arr.shape}")
    arr = arr.astype(np.float64)
    if len(arr) < MIN_CITIES:
        raise ValueError(f"{where}: {len(arr)} cities, a TSP instance needs at least {MIN_CITIES}")
    _check_count(len(arr), where)
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{where}: city {k} has a non-finite coordinate {arr[k].tolist()}")
    big = (np.abs(arr) > MAX_COORDINATE).any(axis=1)
    if big.any():
        k = int(np.flatnonzero(big)[0])
        raise ValueError(
            f"{where}: city {k} has a coordinate {arr[k].tolist()} beyond the largest supported magnitude, {MAX_COORDINATE:g}"
        )
    return arr


def _check_count(n: int, where: str) -> None:
    if n > MAX_CITIES:
        raise ValueError(f"{where}: {n} cities, above the largest supported count, {MAX_CITIES}")


def distance_matrix(coords: np.ndarray) -> np.ndarray:
    """Euclidean distances, ``(n, n)`` float64 (built a block of rows at a time: no ``(n, n, 2)`` temporary)."""
    n = len(coords)
    out = np.empty((n, n))
    step = max(1, 2**20 // max(n, 1))
    for s in range(0, n, step):
        d = coords[s : s + step, None, :] - coords[None, :, :]
        out[s : s + step] = np.sqrt((d * d).sum(axis=-1))
    return out


class CoordinateDistances:
    """The distances of :func:`distance_matrix`, computed from the coordinates where they are read (O(n) memory).

    ``d[i]`` is row ``i``; ``d[i, j]`` takes integers or index arrays (broadcast), as a matrix would; every value is
    bit-identical to the matrix's (the same operations in the same order), so a heuristic finds the same tour.
    """

    def __init__(self, coords: np.ndarray) -> None:
        self.coords = np.asarray(coords, dtype=np.float64)

    def __len__(self) -> int:
        return len(self.coords)

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, tuple):
            i, j = key
            d = self.coords[i] - self.coords[j]
        else:
            d = self.coords[key] - self.coords
        return np.sqrt((d * d).sum(axis=-1))


def tour_length(coords: np.ndarray, tour: Any) -> float:
    """Length of the closed tour (back to its first city), recomputed from the coordinates."""
    t = np.asarray(tour, dtype=np.int64)
    p = coords[t]
    q = coords[np.roll(t, -1)]
    return float(math.fsum(np.sqrt(((p - q) ** 2).sum(axis=1)).tolist()))


def check_tour(tour: Any, n_cities: int) -> list[str]:
    """Problems of ``tour`` as a tour of ``n_cities`` cities (empty when it is one): a permutation of
    ``0 .. n-1`` that starts at city 0."""
    try:
        t = np.asarray(tour)
    except (TypeError, ValueError):
        return [f"the tour is not a list of city indices: {str(tour)[:60]}"]
    if t.ndim != 1 or not (np.issubdtype(t.dtype, np.integer) or len(t) == 0):
        return [f"the tour is not a flat list of integer city indices: {str(tour)[:60]}"]
    errors = []
    if len(t) != n_cities:
        errors.append(f"the tour visits {len(t)} cities, the instance has {n_cities}")
    elif sorted(t.tolist()) != list(range(n_cities)):
        missing = sorted(set(range(n_cities)) - set(t.tolist()))
        errors.append(f"the tour is not a permutation of the cities (missing {missing[:5]})")
    if len(t) and int(t[0]) != 0:
        errors.append(f"the tour starts at city {int(t[0])}, not 0")
    return errors

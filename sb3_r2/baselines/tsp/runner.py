"""The TSP solve runner: every instance of a set solved by one method, each tour checked (a permutation of all
cities from city 0) and its length recomputed from the coordinates before it is returned or written.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np

from sb3_r2.baselines import SolveOptions, get_method, method_defaults
from sb3_r2.baselines.runner import finishing
from sb3_r2.common.files import check_writable
from sb3_r2.common.locking import exclusive_lock
from sb3_r2.envs.tsp.instances import TSPInstanceSet, TSPSolution, save_tsp_solutions
from sb3_r2.envs.tsp.tours import check_tour, tour_length

__all__ = ["method_settings", "solve_tsp_instance", "solve_tsp_instances", "solve_tsp_to_file"]


def solve_tsp_instance(method: str, opts: SolveOptions, iid: str, coords: np.ndarray) -> TSPSolution:
    """Solve, time and check one instance.

    :raises RuntimeError: the method returned something that is not a tour of the instance (a bug).
    """
    solve = get_method(method, "tsp")
    t0 = time.perf_counter()
    res = solve(np.asarray(coords), opts)
    seconds = time.perf_counter() - t0
    errors = check_tour(res.tour, len(coords))
    if errors:
        raise RuntimeError(f"method {method!r} returned no valid tour for instance {iid!r}: {errors[0]}")
    tour = np.asarray(res.tour, np.int64)
    return TSPSolution(iid, tour, tour_length(coords, tour), seconds, dict(res.extra))


def solve_tsp_instances(
    instances: TSPInstanceSet, method: str, opts: SolveOptions, *, progress: bool = False
) -> list[TSPSolution]:
    """Run ``method`` on every instance (after one untimed warm-up solve of the first, so that loading a model or
    compiling does not count against the first instance)."""
    get_method(method, "tsp")
    opts = method_defaults(method, opts, "tsp")
    if method not in ("ortools", "exact"):  # ortools would spend its whole time limit; exact may refuse the size
        first = instances.coords[0]
        get_method(method, "tsp")(first, replace(opts, simulations=min(opts.simulations, 2)))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(instances), desc=method, unit="inst", file=sys.stderr)
    out = []
    try:
        for iid, coords in zip(instances.ids, instances.coords):
            out.append(solve_tsp_instance(method, opts, iid, coords))
            if bar is not None:
                bar.update()
    finally:
        if bar is not None:
            bar.close()
    return out


def solve_tsp_to_file(
    path: str | os.PathLike, instances: TSPInstanceSet, method: str, opts: SolveOptions, *, progress: bool = False
) -> list[TSPSolution]:
    """Solve ``instances`` and write the solutions file ``path`` (checked writable before anything is solved; every
    tour is checked against its instance again as it is written). As bin packing's
    :func:`~sb3_r2.baselines.runner.solve_to_file`, the run holds an exclusive lock on ``path``
    (:func:`~sb3_r2.common.locking.exclusive_lock`, ``path.lock``) from before the first tour to the written file: a
    second run on the same ``path`` is refused at once.

    :raises ~sb3_r2.common.locking.OutputInUseError: when another run holds ``path``'s lock (one line naming it).
    """
    get_method(method, "tsp")
    check_writable(path)
    with exclusive_lock(path, owner=f"solving {len(instances)} TSP instances with {method}"):
        sols = solve_tsp_instances(instances, method, opts, progress=progress)
        finishing()  # in a recording_interrupts block, a signal from here waits for the (quick) write
        save_tsp_solutions(path, method, sols, instances, settings=method_settings(method, opts))
    return sols


def method_settings(method: str, opts: SolveOptions) -> dict[str, Any] | None:
    """The settings ``method`` plays with, defaults included (a solutions file's ``"settings"``): ``r2``'s search
    settings; ``None`` for the other methods (their settings are per tour, e.g. OR-Tools' ``time_limit``)."""
    if method != "r2":
        return None
    opts = method_defaults(method, opts, "tsp")
    out: dict[str, Any] = {"model": opts.model, "simulations": opts.simulations, "search": opts.search}
    if opts.incumbent is False:
        out["incumbent"] = False
        return out
    out["rollout_mix"] = opts.rollout_mix
    out["starts"] = int(opts.extra["tsp_starts"])
    out["transforms"] = int(opts.extra["tsp_transforms"])
    if opts.max_considered_actions is not None:
        out["max_considered_actions"] = opts.max_considered_actions
    return out

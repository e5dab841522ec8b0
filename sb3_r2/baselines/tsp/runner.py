"""The TSP solve runner: every instance of a set solved by one method (in this process or in worker processes,
``jobs``), each tour checked (a permutation of all cities from city 0) and its length recomputed from the
coordinates before it is returned, kept in the partial file an interrupted run resumes from, or written.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from sb3_r2.baselines import SolveOptions, get_method, method_defaults
from sb3_r2.baselines.runner import (
    MODEL_METHODS,
    _sigint_ignored,
    _stop_workers,
    finishing,
    partial_path,
    stop_if_interrupted,
)
from sb3_r2.common.files import check_input_file, check_writable
from sb3_r2.common.locking import exclusive_lock
from sb3_r2.common.workers import cpu_count, exit_with_parent
from sb3_r2.envs.partial_solutions import append_record, open_appended_solutions
from sb3_r2.envs.tsp.instances import (
    InstanceFileError,
    TSPInstanceSet,
    TSPSolution,
    check_solution,
    parse_tsp_solution,
    save_tsp_solutions,
    tsp_solution_record,
)
from sb3_r2.envs.tsp.tours import check_tour, tour_length

__all__ = [
    "method_settings",
    "solve_tsp_instance",
    "solve_tsp_instances",
    "solve_tsp_to_file",
    "tsp_partial_path",
    "tsp_run_header",
]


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


def _warm_up(method: str, opts: SolveOptions, coords: np.ndarray) -> None:
    """Solve ``coords`` once, untimed and discarded, so that loading a model or compiling does not count against the
    first timed instance of a process (``ortools`` would spend its whole time limit, ``exact`` may refuse the size)."""
    if method not in ("ortools", "exact"):
        get_method(method, "tsp")(coords, replace(opts, simulations=min(opts.simulations, 2)))


def _init_worker(method: str, opts: SolveOptions, coords: np.ndarray, parent_pid: int) -> None:
    exit_with_parent(parent_pid)  # a parent killed by kill -9 takes its workers with it
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent alone handles Ctrl-C (as bin packing's workers)
    _warm_up(method, opts, coords)


def solve_tsp_instances(
    instances: TSPInstanceSet,
    method: str,
    opts: SolveOptions,
    *,
    progress: bool = False,
    jobs: int = 1,
    on_solution: Callable[[TSPSolution], None] | None = None,
) -> list[TSPSolution]:
    """Run ``method`` on every instance (after one untimed warm-up solve of the first, so that loading a model or
    compiling does not count against the first instance).

    :param jobs: worker processes solving instances side by side, as bin packing's
        :func:`~sb3_r2.baselines.runner.solve_instances` (1: in this process; at most the CPU count are started).
        Every TSP method is deterministic per instance (the searches play without exploration noise, ``mcts`` seeds
        its roll-outs from ``opts.seed`` per instance), so the tours do not depend on ``jobs``; the times do when the
        jobs exceed the free cores.
    :param on_solution: called with each checked solution as soon as it is solved, in the order they finish (with
        ``jobs > 1`` not always the instances' order), e.g. to keep it in a partial file.
    :return: the solutions in the instances' order.
    """
    get_method(method, "tsp")
    opts = method_defaults(method, opts, "tsp")
    n = len(instances)
    jobs = min(jobs, cpu_count())
    # here also before workers start: an error a worker's initializer raises (a refused model file) would reach this
    # process only as BrokenProcessPool, without its message
    _warm_up(method, opts, instances.coords[0])
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=method, unit="inst", file=sys.stderr)
    out: list[TSPSolution | None] = [None] * n

    def done(k: int, sol: TSPSolution) -> None:
        out[k] = sol
        if on_solution is not None:
            on_solution(sol)
        if bar is not None:
            bar.update()

    try:
        if jobs <= 1 or n <= 1:
            for k, (iid, coords) in enumerate(zip(instances.ids, instances.coords)):
                done(k, solve_tsp_instance(method, opts, iid, coords))
                stop_if_interrupted()
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            # spawn: torch and OpenMP do not survive fork in a process that has used them
            with ProcessPoolExecutor(
                max_workers=min(jobs, n),
                mp_context=mp.get_context("spawn"),
                initializer=_init_worker,
                initargs=(method, opts, instances.coords[0], os.getpid()),
            ) as pool:
                try:
                    with _sigint_ignored():  # the workers start in submit, and are born ignoring it
                        futures = {
                            pool.submit(solve_tsp_instance, method, opts, iid, coords): k
                            for k, (iid, coords) in enumerate(zip(instances.ids, instances.coords))
                        }
                    for f in as_completed(futures):
                        done(futures[f], f.result())
                except BaseException:
                    _stop_workers(pool)  # an error or Ctrl-C should not wait for the other instances
                    raise
    finally:
        if bar is not None:
            bar.close()
    return [s for s in out if s is not None]


def tsp_partial_path(path: str | os.PathLike) -> str:
    """Where :func:`solve_tsp_to_file` keeps the instances solved so far: ``x.json`` -> ``x.partial.jsonl`` (bin
    packing's :func:`~sb3_r2.baselines.runner.partial_path`)."""
    return partial_path(path)


def _model_files(method: str, instances: TSPInstanceSet, opts: SolveOptions) -> list[str]:
    """The model files ``method`` reads on these instances: ``opts.model``, or the shipped model nearest each
    instance's city count (:func:`~sb3_r2.r2zero.inference.default_tsp_model_path`); none for a method without one."""
    if method not in MODEL_METHODS or method == "r2-cpsat":
        return []
    if opts.model is not None:
        return [os.fspath(opts.model)]
    from sb3_r2.r2zero.inference import default_tsp_model_path

    return sorted({os.fspath(default_tsp_model_path(len(c))) for c in instances.coords})


def _sha256(path: str) -> str:
    check_input_file(path, "model")
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def tsp_run_header(method: str, instances: TSPInstanceSet, opts: SolveOptions) -> dict[str, Any]:
    """What decides a run's tours, as its partial file's header names it: the method, its options (defaults filled
    in; not ``trust_pickle`` or ``trees``, which change no tour) and the SHA-256 of every model file it reads, so a
    resumed run with other settings, or a model retrained in place, is refused."""
    opts = method_defaults(method, opts, "tsp")
    options = {k: v for k, v in asdict(opts).items() if k not in ("trust_pickle", "trees")}
    run: dict[str, Any] = {"problem": "tsp", "method": method, "options": options}
    models = {os.path.basename(p): _sha256(p) for p in _model_files(method, instances, opts)}
    if models:
        run["model_sha256"] = models
    return run


def solve_tsp_to_file(
    path: str | os.PathLike,
    instances: TSPInstanceSet,
    method: str,
    opts: SolveOptions,
    *,
    progress: bool = False,
    jobs: int = 1,
    describe: Callable[[TSPSolution], dict[str, Any]] | None = None,
) -> tuple[list[TSPSolution], int]:
    """Solve ``instances`` and write the solutions file ``path``, keeping every solved instance on the way, as bin
    packing's :func:`~sb3_r2.baselines.runner.solve_to_file` does.

    Each checked solution is appended to the partial file (:func:`tsp_partial_path`) as soon as it is solved, and a
    run interrupted at any moment resumes from it with only the missing instances (every method is deterministic per
    instance, so the resumed file holds the tours an uninterrupted run writes; kept instances keep the times measured
    when they were solved). The partial file's header (:func:`tsp_run_header`) names the method, its options and its
    model files' SHA-256: resuming with others is refused, and so is a kept tour that is not one of its instance's
    (another instances file with the same ids). The partial file is removed once ``path`` is written, and when the
    run fails before it holds any solution. ``path`` and the partial file are checked writable before anything is
    solved, and the run holds an exclusive lock on ``path`` (:func:`~sb3_r2.common.locking.exclusive_lock`,
    ``path.lock``) from before the partial file is read to the written file: a second run on the same ``path`` is
    refused at once. Every tour is checked against its instance again as it is written.

    :param jobs: as in :func:`solve_tsp_instances`; not part of the header (the tours do not depend on it).
    :param describe: more fields for each solution's record, from the solution (e.g. TSPLIB's length and the gap to
        the optimum, :meth:`~sb3_r2.baselines.tsp.tsplib.TSPLIBInstance.describe`), added before it is kept.
    :return: the solutions in the instances' order, and how many of them were kept from an earlier run.
    :raises InstanceFileError: on a partial file of another run, or a kept tour that does not fit.
    :raises ~sb3_r2.common.locking.OutputInUseError: when another run holds ``path``'s lock (one line naming it).
    """
    get_method(method, "tsp")
    part = tsp_partial_path(path)
    check_writable(path)
    check_writable(part)
    with exclusive_lock(path, owner=f"solving {len(instances)} TSP instances with {method}"):
        return _solve_tsp_to_file_locked(path, part, instances, method, opts, progress=progress, jobs=jobs, describe=describe)


def _solve_tsp_to_file_locked(
    path: str | os.PathLike,
    part: str,
    instances: TSPInstanceSet,
    method: str,
    opts: SolveOptions,
    *,
    progress: bool,
    jobs: int,
    describe: Callable[[TSPSolution], dict[str, Any]] | None,
) -> tuple[list[TSPSolution], int]:
    """:func:`solve_tsp_to_file` once it holds the lock on ``path``."""
    opts = method_defaults(method, opts, "tsp")
    run = tsp_run_header(method, instances, opts)
    coords = dict(zip(instances.ids, instances.coords))
    held = open_appended_solutions(part, 0, run, parse=parse_tsp_solution)
    have: dict[str, TSPSolution] = {}
    for s in held:
        if s.id not in coords:
            continue
        try:
            check_solution(s, coords[s.id])
        except ValueError as e:
            raise InstanceFileError(f"{part}: {e} (it does not fit that instance): remove the file") from None
        have[s.id] = s
    kept = len(have)
    if kept and progress:
        print(f"{os.path.basename(path)}: resuming, {kept} of {len(instances)} instances already solved", file=sys.stderr)
    todo = [k for k, iid in enumerate(instances.ids) if iid not in have]
    appending = False

    def keep(s: TSPSolution) -> None:
        nonlocal appending
        if describe is not None:
            s.extra.update(describe(s))
        appending = True  # before the write: a file that an interrupted append may have reached is kept
        append_record(part, tsp_solution_record(s))
        stop_if_interrupted()

    try:
        if todo:
            rest = TSPInstanceSet([instances.coords[k] for k in todo], [instances.ids[k] for k in todo])
            for s in solve_tsp_instances(rest, method, opts, progress=progress, jobs=jobs, on_solution=keep):
                have[s.id] = s
        sols = [have[iid] for iid in instances.ids]
        finishing()  # in a recording_interrupts block, a signal from here waits for the (quick) writes
        save_tsp_solutions(path, method, sols, instances, settings=method_settings(method, opts))
    except BaseException:
        if not held and not appending:  # only the header: nothing to resume, so nothing is left behind
            with contextlib.suppress(OSError):
                os.remove(part)
        raise
    os.remove(part)
    return sols, kept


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

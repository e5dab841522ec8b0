"""The solve runner: every instance of a set solved by one method, checked, and kept on the way.

:func:`solve_instances` runs a method of :mod:`sb3_r2.baselines` on each instance (in this process or in a pool
of worker processes) and checks every packing; :func:`solve_to_file` writes the solutions file and appends each
solution to a partial file first (:func:`partial_path`), from which an interrupted run resumes. ``sb3-r2 solve``,
``benchmark`` and ``demo`` run on it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from sb3_r2.baselines import BATCH_METHODS, SolveOptions, get_method, method_defaults
from sb3_r2.common.files import check_input_file, check_writable
from sb3_r2.common.interrupts import STOP_SIGNALS, restore_handlers
from sb3_r2.common.locking import exclusive_lock
from sb3_r2.common.workers import cpu_count, exit_with_parent
from sb3_r2.envs.geometry import check_packing, packing_reward
from sb3_r2.envs.instances import (
    InstanceFileError,
    InstanceSet,
    Solution,
    save_solutions,
)
from sb3_r2.envs.partial_solutions import append_solution, open_appended_solutions

__all__ = [
    "MODEL_METHODS",
    "describe_model_choice",
    "finishing",
    "instances_size",
    "model_path",
    "model_sha256",
    "partial_path",
    "recording_interrupts",
    "resolve_model",
    "solve_instances",
    "solve_to_file",
    "stop_if_interrupted",
]

#: the methods that read ``--model``, and the keyword arguments of
#: :func:`~sb3_r2.r2zero.inference.default_model_path` that give their default model for a dimension
MODEL_METHODS: dict[str, dict[str, str]] = {
    "r2": {},
    "r2-net": {},
    "r2-cpsat": {},
    "supervised": {"kind": "supervised"},
}

#: the signals received in the innermost :func:`recording_interrupts` block (``None`` outside one)
_received: list[int] | None = None
#: whether that block is finishing (:func:`finishing`): its signals are recorded, not raised
_finishing = False


@contextlib.contextmanager
def recording_interrupts() -> Iterator[list[int]]:
    """Within the block, Ctrl-C and SIGTERM raise KeyboardInterrupt (so a long instance stops at once; SIGTERM would
    otherwise kill the process without a word) and are also recorded in the yielded list, so that whatever exception
    one turns into on its way out is known to be it, and which signal it was. The previous handlers are restored
    after the block.

    A KeyboardInterrupt raised inside a ctypes callback (llvmlite's, while numba compiles) cannot propagate: Python
    prints it as "Exception ignored" and goes on. That print is suppressed here, and :func:`stop_if_interrupted`
    (called after each solved instance) raises it again.

    From :func:`finishing` on, a signal is only recorded: the block's last writes complete, and its caller finds the
    signal in the list. A block that ends without an exception has its files complete: in the ``sb3-r2`` process
    the signals are then ignored until it exits (:func:`~sb3_r2.common.interrupts.restore_handlers`), so that a
    SIGTERM during the summary line or the interpreter's shutdown does not kill it with status 143."""
    global _received, _finishing
    got: list[int] = []

    def handler(signum: int, frame: object) -> None:
        got.append(signum)
        if not _finishing:
            raise KeyboardInterrupt

    previous_hook = sys.unraisablehook

    def unraisable(u: Any) -> None:
        if not (got and isinstance(u.exc_value, KeyboardInterrupt)):
            previous_hook(u)

    before: dict[int, Any] = {}
    try:
        for sig in STOP_SIGNALS:
            before[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread: signals go elsewhere
        yield got
        return
    outer, _received, sys.unraisablehook = _received, got, unraisable
    outer_finishing, _finishing = _finishing, False
    finished = False
    try:
        yield got
        finished = True
    finally:
        restore_handlers(before, stopped=bool(got), finished=finished)
        _received, _finishing, sys.unraisablehook = outer, outer_finishing, previous_hook


def finishing() -> None:
    """Say that the innermost :func:`recording_interrupts` block has done its work but for its last, short writes:
    from here to the block's end a signal is recorded but raises nothing, so the writes complete and a run whose
    files are then whole is not reported as interrupted. No effect outside such a block."""
    global _finishing
    if _received is not None:
        _finishing = True


def stop_if_interrupted() -> None:
    """Raise the KeyboardInterrupt of a signal :func:`recording_interrupts` recorded but that was swallowed."""
    if _received and not _finishing:
        raise KeyboardInterrupt


def _solve_one(method: str, dim: int, opts: SolveOptions, iid: str, items: np.ndarray) -> Solution:
    """Solve, time and check one instance (top level, so worker processes can run it)."""
    solve = get_method(method)
    t0 = time.perf_counter()
    res = solve(np.asarray(items), dim, opts)
    seconds = time.perf_counter() - t0
    errors = check_packing(items, res.positions, res.sizes, support=opts.support)
    if errors:
        raise RuntimeError(f"method {method!r} produced an infeasible packing for instance {iid!r}: {errors[0]}")
    reward = packing_reward(items, res.positions, res.sizes)
    return Solution(iid, np.asarray(res.positions), np.asarray(res.sizes), reward, seconds, dict(res.extra))


def _batch_size(method: str, opts: SolveOptions) -> int:
    trees = 1 if opts.trees is None else opts.trees
    if isinstance(trees, bool) or not isinstance(trees, (int, np.integer)) or trees < 1:
        raise ValueError(f"trees must be an integer >= 1, got {trees!r}")
    return int(trees) if method in BATCH_METHODS else 1


def _solve_batch(method: str, dim: int, opts: SolveOptions, ids: list[str], items: list[np.ndarray]) -> list[Solution]:
    """Solve ``items`` together (one lockstep search), check every packing; each instance's ``seconds`` is the
    batch's time divided by its size (the throughput view: the instances were solved side by side)."""
    if len(items) == 1:
        return [_solve_one(method, dim, opts, ids[0], items[0])]
    solve_batch = get_method(method, batch=True)
    t0 = time.perf_counter()
    results = solve_batch([np.asarray(x) for x in items], dim, opts)
    seconds = (time.perf_counter() - t0) / len(items)
    out = []
    for iid, it, res in zip(ids, items, results):
        errors = check_packing(it, res.positions, res.sizes, support=opts.support)
        if errors:
            raise RuntimeError(f"method {method!r} produced an infeasible packing for instance {iid!r}: {errors[0]}")
        reward = packing_reward(it, res.positions, res.sizes)
        out.append(Solution(iid, np.asarray(res.positions), np.asarray(res.sizes), reward, seconds, dict(res.extra)))
    return out


def _warm_up(method: str, dim: int, opts: SolveOptions) -> None:
    """With options whose defaults are filled in (:func:`~sb3_r2.baselines.method_defaults`), solve a two-item
    instance, untimed and discarded, so that the first timed instance of a process does not pay for loading a model
    file or compiling the env's kernels (the model is cached per process)."""
    items = np.ones((2, dim), dtype=np.int64)
    get_method(method)(items, dim, replace(opts, simulations=min(opts.simulations, 4)))


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT within the block. Ctrl-C in a terminal reaches the whole process group, and the parent alone
    should handle it (stop the workers, one line): a worker process started here inherits the ignored signal
    from its first instruction, so one still importing cannot print a KeyboardInterrupt traceback either."""
    try:
        before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _init_worker(method: str, dim: int, opts: SolveOptions, parent_pid: int) -> None:
    exit_with_parent(parent_pid)  # a parent killed by kill -9 takes its workers with it
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as it was inherited (_sigint_ignored), whoever started the pool
    _warm_up(method, dim, opts)


def _stop_workers(pool: object) -> None:
    """End the worker processes now, rather than waiting for the running instances (a CP-SAT instance can take
    its whole time limit); the pool then counts as broken, and the queued instances fail with it."""
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    # before 3.14 only through the pool's own list; the futures are not cancelled first, as Python 3.11's pool
    # then fails (InvalidStateError, from its thread) when it marks them broken
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()


def solve_instances(
    instances: InstanceSet,
    method: str,
    opts: SolveOptions,
    *,
    progress: bool = False,
    jobs: int = 1,
    on_solution: Callable[[Solution], None] | None = None,
    on_start: Callable[[SolveOptions], None] | None = None,
) -> list[Solution]:
    """Run ``method`` on every instance; every packing is checked for feasibility before it is returned.

    ``opts.trees = N`` (``r2``) solves N instances at a time in one lockstep search (each of a batch gets the batch's
    time divided by N as its ``seconds``); the packings are the same as one at a time.

    :param jobs: worker processes solving instances side by side (1: in this process; at most the CPU count,
        :func:`~sb3_r2.common.workers.cpu_count`, are started: more would only share the cores). Each instance is
        still solved, and timed, on its own, and every method is deterministic per instance, so the
        packings do not depend on ``jobs``; the times do when ``jobs`` (times CP-SAT's ``workers``)
        exceeds the free cores.
    :param on_solution: called with each solution as soon as it is checked, in the order they finish (with
        ``jobs > 1`` not always the instances' order), e.g. to save it before the next one is done.
    :param on_start: called once the method has solved a first, untimed instance (the model it reads loaded), with
        the options it solves with (``model``: the file chosen, :func:`resolve_model`), e.g. to say which model that is.
    :return: the solutions in the instances' order.
    :raises RuntimeError: if a method returns an infeasible packing (a bug: never written to a file).
    """
    get_method(method)  # an unknown method or a missing extra fails here, before any process starts
    opts = resolve_model(method, instances, method_defaults(method, opts, dim=instances.dim))
    # once here, before the progress bar (a method refusing the dimension fails in one line), and before any worker:
    # an error a worker's initializer raises (a refused model file) reaches the parent only as BrokenProcessPool,
    # without its message
    _warm_up(method, instances.dim, opts)
    if on_start is not None:
        on_start(opts)
    n = len(instances)
    jobs = min(jobs, cpu_count())
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=method, unit="inst", file=sys.stderr)
    out: list[Solution | None] = [None] * n

    def done(k: int, sol: Solution) -> None:
        out[k] = sol
        if on_solution is not None:
            on_solution(sol)
        if bar is not None:
            bar.update()

    size = _batch_size(method, opts)
    try:
        if size > 1 and (jobs <= 1 or n <= size):
            for lo in range(0, n, size):
                ids, items = instances.ids[lo : lo + size], instances.items[lo : lo + size]
                for k, sol in enumerate(_solve_batch(method, instances.dim, opts, list(ids), list(items))):
                    done(lo + k, sol)
        elif jobs <= 1 or n <= 1:
            for k, (iid, items) in enumerate(zip(instances.ids, instances.items)):
                done(k, _solve_one(method, instances.dim, opts, iid, items))
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            # spawn: torch and OpenMP do not survive fork in a process that has used them
            with ProcessPoolExecutor(
                max_workers=min(jobs, n),
                mp_context=mp.get_context("spawn"),
                initializer=_init_worker,
                initargs=(method, instances.dim, opts, os.getpid()),
            ) as pool:
                # batches of `size` instances (one each without lockstep): a worker solves a batch in one search
                ids_of, items_of = instances.ids, instances.items
                chunks = [(lo, list(ids_of[lo : lo + size]), list(items_of[lo : lo + size])) for lo in range(0, n, size)]
                try:
                    with _sigint_ignored():  # the workers start in submit, and are born ignoring it
                        futures = {
                            pool.submit(_solve_batch, method, instances.dim, opts, ids, it): lo for lo, ids, it in chunks
                        }
                    for f in as_completed(futures):
                        for k, sol in enumerate(f.result()):
                            done(futures[f] + k, sol)
                except BaseException:
                    _stop_workers(pool)  # an error or Ctrl-C should not wait for the other instances
                    raise
    finally:
        if bar is not None:
            bar.close()
    return [s for s in out if s is not None]


def partial_path(path: str | os.PathLike) -> str:
    """Where :func:`solve_to_file` keeps the instances solved so far: ``x.json`` -> ``x.partial.jsonl``."""
    return os.fspath(path).removesuffix(".json") + ".partial.jsonl"


def instances_size(instances: InstanceSet) -> tuple[int, int]:
    """``(items, side)`` of a set, as the model choice reads them: its largest item count and its most common side
    (:func:`~sb3_r2.r2zero.model_info.instance_side`)."""
    from collections import Counter

    from sb3_r2.r2zero.model_info import instance_side

    sides = Counter(instance_side(items) for items in instances.items)
    return instances.max_items, sides.most_common(1)[0][0] if sides else 10


def model_path(method: str, dim: int, opts: SolveOptions, instances: InstanceSet | None = None) -> str | os.PathLike | None:
    """The model file ``method`` reads: ``opts.model``, or the shipped one nearest to ``instances`` (dimension, then
    the family of its ``generator`` header, then items, then side; :func:`sb3_r2.r2zero.shipped.nearest_model`;
    without ``instances``: the 10-item one); ``None`` for a method without a model.

    :raises FileNotFoundError: when no shipped model of the method fits ``dim``.
    """
    if method not in MODEL_METHODS:
        return None
    if opts.model is not None:
        return opts.model
    # imported here, not at the top: sb3_r2.r2zero loads torch, which a worker solving with ep or lego never needs
    from sb3_r2.r2zero.shipped import nearest_model

    n_items, side = instances_size(instances) if instances is not None and len(instances) else (None, None)
    family = (instances.generator or {}).get("name") if instances is not None else None
    if family == "uniform":
        side = None  # nothing was cut from a square/cube: the side of the total volume tells nothing
    kind = MODEL_METHODS[method].get("kind", "r2")
    return nearest_model(dim, kind, n_items=n_items, side=side, generator=family).path


def describe_model_choice(path: str | os.PathLike, instances: InstanceSet, *, given: bool = False) -> str:
    """One line on the model chosen for ``instances``: ``"binpack3d_10.zip (3D, 10 items, side 10) for 20-item
    side-30 3D instances"``, ``"... for 20-item uniform 3D instances (edges 2 to 15)"`` (with ``given``: the path,
    as ``--model``)."""
    from sb3_r2.r2zero.model_info import describe
    from sb3_r2.r2zero.shipped import model_trained_on

    trained_on = model_trained_on(path)
    about = f" (trained on {describe(trained_on)})" if trained_on is not None else ""
    n_items, side = instances_size(instances) if len(instances) else ("?", "?")
    name = f"--model {os.fspath(path)}" if given else f"the shipped model {os.path.basename(path)}"
    family = instances.generator or {}
    if family.get("name") == "uniform":
        edges = f"edges {family.get('edge_min', '?')} to {family.get('edge_max', '?')}"
        return f"{name}{about} for {n_items}-item uniform {instances.dim}D instances ({edges})"
    return f"{name}{about} for {n_items}-item side-{side} {instances.dim}D instances"


def resolve_model(method: str, instances: InstanceSet, opts: SolveOptions) -> SolveOptions:
    """``opts`` with ``model`` set to the file ``method`` reads for this set (:func:`model_path`), so that every
    instance of a set, in any worker, is solved with the one model its solutions file records."""
    path = model_path(method, instances.dim, opts, instances)
    return opts if path is None or opts.model is not None else replace(opts, model=os.fspath(path))


def model_sha256(method: str, dim: int, opts: SolveOptions) -> str | None:
    """The SHA-256 of the model file ``method`` reads (:func:`model_path`); ``None`` for a method without a model.
    A resumed run compares it, so a model retrained in place is noticed.

    :raises FileNotFoundError: when the model file is missing.
    :raises ValueError: when it is a folder, or not a regular file (a FIFO would block the read).
    """
    path = model_path(method, dim, opts)
    if path is None:
        return None
    check_input_file(path, "model")
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def solve_to_file(
    path: str | os.PathLike,
    instances: InstanceSet,
    method: str,
    opts: SolveOptions,
    *,
    progress: bool = False,
    jobs: int = 1,
    on_start: Callable[[SolveOptions], None] | None = None,
) -> tuple[list[Solution], int]:
    """Solve ``instances`` into the solutions file ``path``, keeping every solved instance on the way.

    Each solution is appended to :func:`partial_path` as soon as it is checked, and a run interrupted at any
    moment resumes from it with only the missing instances. Every method is deterministic per instance, so
    the resumed file holds the packings an uninterrupted run would write (the resumed instances keep the
    times measured when they were solved). The partial file's header names the method, ``opts`` and the SHA-256
    of the model file a model method reads; resuming with others is refused (a header with no solution after it
    is replaced instead), and a kept packing that does not fit its instance (another instances file with the
    same ids) is an error, and so is a partial file without a header (its run is unknown). The partial file is
    removed once ``path`` is written, and when the run fails (or is interrupted) before it holds any solution.
    ``path`` and the partial file are checked to be writable (regular files, or new) before anything is solved, and
    the run holds an exclusive lock on ``path`` (:func:`~sb3_r2.common.locking.exclusive_lock`, ``path.lock``) while
    it reads and writes them: a second run on the same ``path`` is refused.

    :param progress: a progress bar, and a line saying how many instances are resumed.
    :param jobs: as in :func:`solve_instances`; not part of the header (the packings do not depend on it).
    :param on_start: as in :func:`solve_instances` (not called when every instance was kept).
    :return: the solutions in the instances' order, and how many of them were kept from an earlier run.
    :raises InstanceFileError: on a partial file of another run, or a kept packing that does not fit.
    :raises ValueError: when ``path`` or the partial file cannot be written (before anything is solved).
    :raises ~sb3_r2.common.locking.OutputInUseError: when another run holds ``path``'s lock (one line naming it).
    """
    get_method(method)  # an unknown method or a missing extra fails before the partial file is touched
    part = partial_path(path)
    check_writable(path)
    check_writable(part)
    with exclusive_lock(path, owner=f"solving {len(instances)} instances with {method}"):
        return _solve_to_file_locked(path, part, instances, method, opts, progress=progress, jobs=jobs, on_start=on_start)


def _solve_to_file_locked(
    path: str | os.PathLike,
    part: str,
    instances: InstanceSet,
    method: str,
    opts: SolveOptions,
    *,
    progress: bool,
    jobs: int,
    on_start: Callable[[SolveOptions], None] | None,
) -> tuple[list[Solution], int]:
    """:func:`solve_to_file` once it holds the lock on ``path``."""
    # trust_pickle only lets a file load: like jobs, it does not change the packings
    # trees (lockstep batches) gives the same packings, like jobs
    # the header names the settings the method plays with, defaults included
    opts = method_defaults(method, opts, dim=instances.dim)
    options = {k: v for k, v in asdict(opts).items() if k not in ("trust_pickle", "trees")}
    for k in ("search", "max_considered_actions", "incumbent", "rollout_mix", "rollout"):  # unset: a header from before them
        if options[k] is None:
            del options[k]
    if not options["polish_iters"]:  # off (None or 0): the packings of a header from before polishing
        del options["polish_iters"]
    if method == "r2" and "incumbent" not in options:  # on by default: a file from before it holds other packings
        options["incumbent"] = True
    run: dict = {"method": method, "dim": instances.dim, "options": options}
    solve_opts = resolve_model(method, instances, opts)  # the header keeps opts as given; the SHA names the model
    sha = model_sha256(method, instances.dim, solve_opts)
    if sha is not None:
        run["model_sha256"] = sha
    items = dict(zip(instances.ids, instances.items))
    have: dict[str, Solution] = {}
    held = open_appended_solutions(part, instances.dim, run)
    for s in held:
        if s.id not in items:
            continue
        errors = check_packing(items[s.id], s.positions, s.sizes, support=opts.support)
        if not errors and not abs(packing_reward(items[s.id], s.positions, s.sizes) - s.reward) <= 1e-9:
            errors = [f"its reward {s.reward} is not the packing's"]
        if errors:
            raise InstanceFileError(f"{part}: solution {s.id!r} does not fit that instance ({errors[0]}): remove the file")
        have[s.id] = s
    kept = len(have)
    if kept and progress:
        print(f"{os.path.basename(path)}: resuming, {kept} of {len(instances)} instances already solved", file=sys.stderr)
    todo = [k for k, iid in enumerate(instances.ids) if iid not in have]
    appending = False

    def keep(s: Solution) -> None:
        nonlocal appending
        appending = True  # before the write: a file that an interrupted append may have reached is kept
        append_solution(part, s)
        stop_if_interrupted()

    try:
        if todo:
            rest = InstanceSet(instances.dim, [instances.items[k] for k in todo], [instances.ids[k] for k in todo])
            for s in solve_instances(
                rest, method, solve_opts, progress=progress, jobs=jobs, on_solution=keep, on_start=on_start
            ):
                have[s.id] = s
        sols = [have[iid] for iid in instances.ids]
        finishing()  # a signal from here waits for the file and the partial file's removal: both are quick
        save_solutions(path, instances.dim, method, sols)
    except BaseException:
        if not held and not appending:  # only the header: nothing to resume, so nothing is left behind
            with contextlib.suppress(OSError):
                os.remove(part)
        raise
    os.remove(part)
    return sols, kept

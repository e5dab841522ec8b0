"""Command line: ``sb3-r2`` (also ``python -m sb3_r2``).

Sub-commands ``generate`` and ``solve`` live here; others (``train``, ``benchmark``, ``demo``) live in
their own modules, listed in :data:`SUBCOMMANDS` as ``"module"`` names that define
``add_arguments(parser)`` and ``run(args) -> int``, imported only when needed.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from sb3_r2.baselines import GUMBEL_DEFAULT_SIMULATIONS, METHODS, MissingDependencyError, SolveOptions, get_method, score
from sb3_r2.common.argtypes import finite_non_negative_float, positive_int
from sb3_r2.common.files import check_input_file, check_writable
from sb3_r2.common.interrupts import STOP_SIGNALS, mark_command_process, restore_handlers
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import check_packing, packing_reward
from sb3_r2.envs.instances import (
    MAX_ITEM_SIDE,
    InstanceFileError,
    InstanceSet,
    Solution,
    append_solution,
    load_instances,
    open_appended_solutions,
    save_instances,
    save_solutions,
)

__all__ = [
    "MODEL_METHODS",
    "console_main",
    "main",
    "model_path",
    "model_sha256",
    "partial_path",
    "solve_instances",
    "solve_to_file",
]

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "train": ("sb3_r2.r2zero.cli", "train an R2Zero model (Algorithm 1)"),
    "benchmark": ("sb3_r2.benchmark", "run every method on test sets and write tables and figures"),
    "ablation": ("sb3_r2.ablation", "the threshold ablation of sec. 5.1 (fig. 2-3) on 2D with 10 items"),
    "demo": ("sb3_r2.demo", "train and compare on a small 10-item instance set (the README's first command)"),
}


#: the methods that read ``--model``, and the function giving their default model's path for a dimension
MODEL_METHODS: dict[str, str] = {
    "r2": "sb3_r2.r2zero.solve:default_model_path",
    "r2-net": "sb3_r2.r2zero.solve:default_model_path",
    "r2-cpsat": "sb3_r2.r2zero.solve:default_model_path",
    "supervised": "sb3_r2.baselines.supervised:default_model_path",
}


class CliError(Exception):
    """An error reported as one line on stderr, exit status 2."""


def _is_interrupt(e: BaseException) -> bool:
    """Whether ``e`` is a Ctrl-C, or an error raised because of one: a KeyboardInterrupt raised while numba's
    dispatcher runs a compiled function comes out as ``SystemError: CPUDispatcher(...) returned a result with an
    exception set``, the KeyboardInterrupt as its cause."""
    seen: set[int] = set()
    todo: list[BaseException] = [e]
    while todo:
        x = todo.pop()
        if id(x) in seen:
            continue
        seen.add(id(x))
        if isinstance(x, KeyboardInterrupt):
            return True
        todo += [c for c in (x.__cause__, x.__context__) if c is not None]
    return False


#: the signals ``solve`` stops on, keeping what it has solved: Ctrl-C, and ``kill``'s default (a batch system's)


#: the signals received in the innermost :func:`_recording_interrupts` block (``None`` outside one)
_received: list[int] | None = None


@contextlib.contextmanager
def _recording_interrupts() -> Iterator[list[int]]:
    """Within the block, Ctrl-C and SIGTERM raise KeyboardInterrupt (so a long instance stops at once; SIGTERM would
    otherwise kill the process without a word) and are also recorded in the yielded list, so that whatever exception
    one turns into on its way out is known to be it, and which signal it was. The previous handlers are restored
    after the block.

    A KeyboardInterrupt raised inside a ctypes callback (llvmlite's, while numba compiles) cannot propagate: Python
    prints it as "Exception ignored" and goes on. That print is suppressed here, and :func:`_stop_if_interrupted`
    (called after each solved instance) raises it again."""
    global _received
    got: list[int] = []

    def handler(signum: int, frame: object) -> None:
        got.append(signum)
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
    try:
        yield got
    finally:
        restore_handlers(before, stopped=bool(got))
        _received, sys.unraisablehook = outer, previous_hook


def _stop_if_interrupted() -> None:
    """Raise the KeyboardInterrupt of a signal :func:`_recording_interrupts` recorded but that was swallowed."""
    if _received:
        raise KeyboardInterrupt


def add_solve_options(p: argparse.ArgumentParser) -> None:
    """Flags of :class:`~sb3_r2.baselines.SolveOptions` (shared by ``solve`` and ``benchmark``)."""
    p.add_argument(
        "--time-limit", type=finite_non_negative_float, default=None, help="seconds per instance (solvers, portfolios)"
    )
    p.add_argument("--workers", type=positive_int, default=None, help="CPU workers for CP-SAT (default: all cores)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument(
        "--simulations",
        type=positive_int,
        default=300,
        help=f"MCTS simulations per move (default: 300; solve --search gumbel: {GUMBEL_DEFAULT_SIMULATIONS})",
    )
    p.add_argument("--model", default=None, help="R2Zero model file (default: the shipped model for the env)")
    p.add_argument(
        "--search", choices=("puct", "gumbel"), default=None, help="tree search of --method r2 (default: the model's)"
    )
    p.add_argument(
        "--max-considered-actions",
        type=positive_int,
        default=None,
        metavar="N",
        help="root actions Gumbel considers (--method r2 --search gumbel; default: the model's, 16)",
    )
    p.add_argument("--starts", type=positive_int, default=1, help="starts of multi-start heuristics (default: 1)")
    p.add_argument("--beam", type=positive_int, default=1, help="beam width of the ep heuristic (default: 1)")
    p.add_argument("--no-support", dest="support", action="store_false", help="drop the centre-of-gravity constraint")
    p.add_argument(
        "--trust-pickle",
        action="store_true",
        help="let a --model file that needs unpickling load (unpickling can run code: only for files you trust)",
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=1,
        help="processes solving instances side by side (default: 1; keep it times --workers within the cores, "
        "as benchmark does for CP-SAT)",
    )


def options_from_args(args: argparse.Namespace) -> SolveOptions:
    simulations = args.simulations
    if simulations is None:  # solve's --simulations not given: the default of the search
        simulations = GUMBEL_DEFAULT_SIMULATIONS if args.search == "gumbel" else 300
    return SolveOptions(
        time_limit=args.time_limit,
        workers=args.workers,
        seed=args.seed,
        simulations=simulations,
        model=args.model,
        starts=args.starts,
        beam=args.beam,
        support=args.support,
        trust_pickle=args.trust_pickle,
        search=args.search,
        max_considered_actions=args.max_considered_actions,
    )


def _check_search_flags(args: argparse.Namespace) -> None:
    """Refuse ``--search``/``--max-considered-actions`` where they would be ignored (one line, exit 2)."""
    flags = (("--search", args.search), ("--max-considered-actions", args.max_considered_actions))
    given = [flag for flag, value in flags if value is not None]
    if given and args.method != "r2":
        raise CliError(f"{given[0]} applies to --method r2 only (the search guided by a network), not {args.method}")
    if args.max_considered_actions is not None and args.search == "puct":
        raise CliError("--max-considered-actions applies to --search gumbel, not puct")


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


def _warm_up(method: str, dim: int, opts: SolveOptions) -> None:
    """Solve a two-item instance, untimed and discarded, so that the first timed instance of a process does not
    pay for loading a model file or compiling the env's kernels (the model is cached per process)."""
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


def _init_worker(method: str, dim: int, opts: SolveOptions) -> None:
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
) -> list[Solution]:
    """Run ``method`` on every instance; every packing is checked for feasibility before it is returned.

    :param jobs: worker processes solving instances side by side (1: in this process). Each instance is
        still solved, and timed, on its own, and every method is deterministic per instance, so the
        packings do not depend on ``jobs``; the times do when ``jobs`` (times CP-SAT's ``workers``)
        exceeds the free cores.
    :param on_solution: called with each solution as soon as it is checked, in the order they finish (with
        ``jobs > 1`` not always the instances' order), e.g. to save it before the next one is done.
    :return: the solutions in the instances' order.
    :raises RuntimeError: if a method returns an infeasible packing (a bug: never written to a file).
    """
    get_method(method)  # an unknown method or a missing extra fails here, before any process starts
    # once here, before the progress bar (a method refusing the dimension fails in one line), and before any worker:
    # an error a worker's initializer raises (a refused model file) reaches the parent only as BrokenProcessPool,
    # without its message
    _warm_up(method, instances.dim, opts)
    n = len(instances)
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

    try:
        if jobs <= 1 or n <= 1:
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
                initargs=(method, instances.dim, opts),
            ) as pool:
                args = enumerate(zip(instances.ids, instances.items))
                try:
                    with _sigint_ignored():  # the workers start in submit, and are born ignoring it
                        futures = {
                            pool.submit(_solve_one, method, instances.dim, opts, iid, items): k for k, (iid, items) in args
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


def partial_path(path: str | os.PathLike) -> str:
    """Where :func:`solve_to_file` keeps the instances solved so far: ``x.json`` -> ``x.partial.jsonl``."""
    return os.fspath(path).removesuffix(".json") + ".partial.jsonl"


def model_path(method: str, dim: int, opts: SolveOptions) -> str | os.PathLike | None:
    """The model file ``method`` reads: ``opts.model``, or its default for ``dim``; ``None`` for a method without a
    model.

    :raises FileNotFoundError: when the method's default model is not installed.
    """
    if method not in MODEL_METHODS:
        return None
    if opts.model is not None:
        return opts.model
    module, func = MODEL_METHODS[method].split(":")
    return getattr(importlib.import_module(module), func)(dim)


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
) -> tuple[list[Solution], int]:
    """Solve ``instances`` into the solutions file ``path``, keeping every solved instance on the way.

    Each solution is appended to :func:`partial_path` as soon as it is checked, and a run interrupted at any
    moment resumes from it with only the missing instances. Every method is deterministic per instance, so
    the resumed file holds the packings an uninterrupted run would write (the resumed instances keep the
    times measured when they were solved). The partial file's header names the method, ``opts`` and the SHA-256
    of the model file a model method reads; resuming with others is refused (a header with no solution after it
    is replaced instead), and a kept packing that does not fit its instance (another instances file with the
    same ids) is an error. The partial file is removed once ``path`` is written, and when the run fails (or is
    interrupted) before it holds any solution. ``path`` and the partial file are checked to be writable (regular
    files, or new) before anything is solved.

    :param progress: a progress bar, and a line saying how many instances are resumed.
    :param jobs: as in :func:`solve_instances`; not part of the header (the packings do not depend on it).
    :return: the solutions in the instances' order, and how many of them were kept from an earlier run.
    :raises InstanceFileError: on a partial file of another run, or a kept packing that does not fit.
    :raises ValueError: when ``path`` or the partial file cannot be written (before anything is solved).
    """
    get_method(method)  # an unknown method or a missing extra fails before the partial file is touched
    part = partial_path(path)
    check_writable(path)
    check_writable(part)
    # trust_pickle only lets a file load: like jobs, it does not change the packings
    options = {k: v for k, v in asdict(opts).items() if k != "trust_pickle"}
    for k in ("search", "max_considered_actions"):  # unset: the header of a run from before they existed
        if options[k] is None:
            del options[k]
    run: dict = {"method": method, "dim": instances.dim, "options": options}
    sha = model_sha256(method, instances.dim, opts)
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
        _stop_if_interrupted()

    try:
        if todo:
            rest = InstanceSet(instances.dim, [instances.items[k] for k in todo], [instances.ids[k] for k in todo])
            for s in solve_instances(rest, method, opts, progress=progress, jobs=jobs, on_solution=keep):
                have[s.id] = s
        sols = [have[iid] for iid in instances.ids]
        save_solutions(path, instances.dim, method, sols)
    except BaseException:
        if not held and not appending:  # only the header: nothing to resume, so nothing is left behind
            with contextlib.suppress(OSError):
                os.remove(part)
        raise
    os.remove(part)
    return sols, kept


def _cmd_generate(args: argparse.Namespace) -> int:
    if args.side > MAX_ITEM_SIDE:
        raise CliError(f"--side must be at most {MAX_ITEM_SIDE} (the largest item side of an instances file), got {args.side}")
    if not 1 <= args.n_items <= args.side**args.dim:
        raise CliError(f"--n-items must be in [1, side**dim = {args.side**args.dim}], got {args.n_items}")
    check_writable(args.out)
    rng = np.random.default_rng(args.seed)
    items = [generate(args.dim, args.n_items, args.side, rng) for _ in range(args.count)]
    save_instances(
        args.out, InstanceSet(args.dim, items, [f"{args.dim}d-{args.n_items}-s{args.seed}-{k}" for k in range(args.count)])
    )
    print(f"wrote {args.count} instances to {args.out}")
    return 0


def _same_file(a: str, b: str) -> bool:
    """Whether ``a`` and ``b`` name one file: the same path once symlinks are resolved, or (both existing) one
    file under two names, e.g. a hard link."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # b does not exist yet
        return False


def _refuse_overwriting(inputs: list[tuple[str, str | os.PathLike]], out: str) -> None:
    """Refuse an ``--out`` (or its partial file) that is one of the ``(what, path)`` files ``solve`` reads.

    :raises CliError: naming the input and which output it is.
    """
    part = partial_path(out)
    for what_in, path in inputs:
        for target, what_out in ((out, "--out"), (part, f"the partial file of --out ({part})")):
            if out and _same_file(os.fspath(path), target):
                name = os.fspath(path)
                raise CliError(f"{what_in} {name} is {what_out}, which solving would overwrite: choose another --out")


def _cmd_solve(args: argparse.Namespace) -> int:
    _check_search_flags(args)
    part = partial_path(args.out)
    # any --model, even one the method does not read: a path given as a model is not a solutions file
    _refuse_overwriting([("--instances", args.instances)] + ([("--model", args.model)] if args.model else []), args.out)
    instances = load_instances(args.instances)
    opts = options_from_args(args)
    if args.model is None:
        try:
            default = model_path(args.method, instances.dim, opts)
        except FileNotFoundError:  # not installed: reported when the model is read
            default = None
        if default is not None:
            _refuse_overwriting([(f"the default model of {args.method}", default)], args.out)
    with _recording_interrupts() as interrupted:
        try:
            progress = not args.quiet and len(instances) > 1
            sols, kept = solve_to_file(args.out, instances, args.method, opts, progress=progress, jobs=args.jobs)
        except BaseException as e:
            if not (interrupted or _is_interrupt(e)):
                raise
            for sig in STOP_SIGNALS:  # a second Ctrl-C does not cut the message short (the handlers are restored after)
                signal.signal(sig, signal.SIG_IGN)
            if os.path.exists(part):
                line = f"solved instances are kept in {part}, the same command resumes"
            else:  # solve_to_file removed a partial file holding no solution
                line = "no instance was solved, nothing was written"
            print(f"sb3-r2 solve: interrupted; {line}", file=sys.stderr)
            return 128 + (interrupted[0] if interrupted else signal.SIGINT)
    rewards = np.array([score(s) for s in sols])
    secs = np.array([s.seconds for s in sols])
    print(
        f"{args.method}: mean reward {rewards.mean():.4f} (± {rewards.std():.4f}), "
        f"optimal {np.mean(rewards >= 1 - 1e-9):.0%}, {secs.mean():.3f} s per instance"
        f"{f' ({kept} kept from an earlier run)' if kept else ''}; wrote {args.out}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sb3-r2", description="Ranked Reward (R2) for bin packing: generate instances, solve them, train, benchmark."
    )
    from sb3_r2 import __version__

    parser.add_argument("--version", action="version", version=f"sb3-r2 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    g = sub.add_parser(
        "generate", help="generate instances (appendix A)", description="Generate an instances file (appendix A)."
    )
    g.add_argument("--dim", type=int, choices=(2, 3), required=True)
    g.add_argument("--n-items", type=positive_int, required=True)
    g.add_argument("--side", type=positive_int, default=10, help="side of the square/cube cut into items (default: 10)")
    g.add_argument("--count", type=positive_int, default=100, help="number of instances (default: 100)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", required=True, help="instances file to write")
    g.set_defaults(func=_cmd_generate)

    s = sub.add_parser("solve", help="solve an instances file", description="Solve every instance of a file with one method.")
    s.add_argument("--method", required=True, choices=sorted(METHODS))
    s.add_argument("--instances", required=True, help="instances file")
    s.add_argument("--out", required=True, help="solutions file to write")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    add_solve_options(s)
    # None: the search's default (options_from_args), 300 for PUCT
    s.set_defaults(func=_cmd_solve, simulations=None)

    for name, (module, help_text) in SUBCOMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name and (e.name == module or module.startswith(e.name + ".")):
                continue  # that part of the package is not built yet
            raise
        p = sub.add_parser(name, help=help_text, description=(mod.__doc__ or help_text).strip().splitlines()[0])
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        # the sub-commands' modules load torch and SB3 here (about a second): Ctrl-C then is the same one line
        parser = build_parser()
    except KeyboardInterrupt:
        print("sb3-r2: interrupted", file=sys.stderr)
        return 130
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (InstanceFileError, MissingDependencyError, CliError, FileNotFoundError, ValueError) as e:
        print(f"sb3-r2 {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BaseException as e:
        if not _is_interrupt(e):
            raise
        print(f"sb3-r2 {args.command}: interrupted", file=sys.stderr)
        return 130


def console_main() -> int:
    """The ``sb3-r2`` command (and ``python -m sb3_r2``): :func:`main` in a process that exits when it returns."""
    mark_command_process()
    return main()


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(console_main())

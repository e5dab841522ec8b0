"""Command line: ``sb3-r2`` (also ``python -m sb3_r2``).

Sub-commands ``generate`` and ``solve`` live here (``solve`` parses its flags and runs
:func:`sb3_r2.baselines.runner.solve_to_file`); others (``train``, ``benchmark``, ``demo``) live in
their own modules, listed in :data:`SUBCOMMANDS` as ``"module"`` names that define
``add_arguments(parser)`` and ``run(args) -> int``, imported only when needed.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sb3_r2.baselines import (
    GUMBEL_DEFAULT_SIMULATIONS,
    MIXED_DEFAULT_SIMULATIONS,
    PAPER_SIMULATIONS,
    PROBLEM_METHODS,
    R2_DEFAULT_ROLLOUT,
    R2_DEFAULT_ROLLOUT_MIX,
    ROLLOUTS,
    MissingDependencyError,
    SolveOptions,
    score,
    utilisation,
)
from sb3_r2.baselines.cost_bounds import bound_summary
from sb3_r2.baselines.runner import (
    MODEL_METHODS,
    describe_model_choice,
    model_path,
    partial_path,
    recording_interrupts,
    solve_to_file,
)
from sb3_r2.common.disk_space import DiskFullError, disk_full_message, is_disk_full
from sb3_r2.common.files import check_writable
from sb3_r2.common.interrupts import STOP_SIGNALS, is_interrupt, late_signal_line, mark_command_process
from sb3_r2.common.workers import check_jobs, cpu_count
from sb3_r2.envs.generator import GENERATORS, check_generator, generate_set
from sb3_r2.envs.instances import (
    MAX_ITEM_SIDE,
    PROBLEMS,
    InstanceFileError,
    InstanceSet,
    load_instances,
    problem_of,
    save_instances,
)
from sb3_r2.experiments.argtypes import finite_non_negative_float, non_negative_int, positive_int
from sb3_r2.search.selection import SEARCH_KINDS, SEARCH_SETTINGS

__all__ = ["add_solve_options", "build_parser", "console_main", "main", "options_from_args"]

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "train": ("sb3_r2.experiments.train", "train an R2Zero model (Algorithm 1)"),
    "benchmark": ("sb3_r2.experiments.benchmark", "run every method on test sets and write tables and figures"),
    "ablation": ("sb3_r2.experiments.ablation", "the threshold ablation of sec. 5.1 (fig. 2-3) on 2D with 10 items"),
    "demo": ("sb3_r2.experiments.demo", "train and compare on a small 10-item instance set (the README's first command)"),
}


class CliError(Exception):
    """An error reported as one line on stderr, exit status 2."""


def add_solve_options(
    p: argparse.ArgumentParser,
    *,
    time_limit_type: Callable[[str], Any] = finite_non_negative_float,
    time_limit_help: str = "seconds per instance (solvers, portfolios)",
) -> None:
    """Flags of :class:`~sb3_r2.baselines.SolveOptions` (shared by ``solve`` and ``benchmark``).

    :param time_limit_type: how ``--time-limit`` is parsed (``benchmark`` also takes ``"match-r2"``).
    :param time_limit_help: its help line.
    """
    p.add_argument("--time-limit", type=time_limit_type, default=None, help=time_limit_help)
    p.add_argument("--workers", type=positive_int, default=None, help="CPU workers for CP-SAT (default: all cores)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument(
        "--simulations",
        type=positive_int,
        default=None,
        help=f"MCTS simulations per move (default: {PAPER_SIMULATIONS}; --search gumbel: {GUMBEL_DEFAULT_SIMULATIONS}; "
        f"--method r2 on bin packing, which mixes roll-outs by default: {MIXED_DEFAULT_SIMULATIONS[3]} in 3D, "
        f"{MIXED_DEFAULT_SIMULATIONS[2]} in 2D)",
    )
    p.add_argument("--model", default=None, help="R2Zero model file (default: the shipped model for the env)")
    p.add_argument(
        "--search", choices=SEARCH_KINDS, default=None, help="tree search of --method r2 (default: the model's)"
    )
    p.add_argument(
        "--max-considered-actions",
        type=positive_int,
        default=None,
        metavar="N",
        help="root actions Gumbel considers (--method r2 --search gumbel; default: the model's, 16)",
    )
    # the search-side levers of --method r2 (docs/search_levers.md); None: the default
    p.add_argument(
        "--incumbent",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="--method r2: answer with the best complete packing the search reached anywhere, when it beats the "
        "played path (default: on; --no-incumbent: the played path)",
    )
    p.add_argument(
        "--rollout-mix",
        type=_mix,
        default=None,
        metavar="LAMBDA",
        help="--method r2: leaf value (1 - LAMBDA) v_net + LAMBDA z of a greedy roll-out (--rollout on bin packing, "
        f"nearest neighbour then 2-opt on the TSP; default: {R2_DEFAULT_ROLLOUT_MIX} on bin packing, 0 on the TSP; 0: "
        "the network's value alone, the paper's search)",
    )
    p.add_argument(
        "--rollout",
        choices=ROLLOUTS,
        default=None,
        help="--method r2: the roll-out policy mixed into the leaf values (default: "
        f"{R2_DEFAULT_ROLLOUT[2]} in 2D, {R2_DEFAULT_ROLLOUT[3]} in 3D; guillotine and guillotine-bssf: 2D only; "
        "portfolio: several per leaf, the best taken)",
    )
    p.add_argument(
        "--polish-iters",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="--method r2 on bin packing: polish the answer by N rounds of ruin and recreate (re-place the items of a "
        "far face of the bin and their neighbours with a roll-out's greedy, keep a packing of no higher cost; seeded by "
        "--seed; default: 1000 in 3D with roll-outs mixed in, at 56 simulations per move unless --simulations, else 0, off; "
        "0 turns it off)",
    )
    p.add_argument(
        "--trees",
        type=positive_int,
        default=None,
        metavar="N",
        help="--method r2: instances searched together in lockstep, same packings (default: 1)",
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
        help=f"processes solving instances side by side (default: 1; at most the CPU count, {cpu_count()} here; keep it "
        "times --workers within the cores, as benchmark does for CP-SAT)",
    )


def options_from_args(args: argparse.Namespace) -> SolveOptions:
    return SolveOptions(
        time_limit=args.time_limit,
        workers=args.workers,
        seed=args.seed,
        simulations=args.simulations,  # None: the method's default (method_defaults)
        model=args.model,
        starts=args.starts,
        beam=args.beam,
        support=args.support,
        trust_pickle=args.trust_pickle,
        search=args.search,
        max_considered_actions=args.max_considered_actions,
        incumbent=args.incumbent,
        rollout_mix=args.rollout_mix,
        rollout=args.rollout,
        polish_iters=args.polish_iters,
        trees=args.trees,
    )


def _mix(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {text!r}") from None
    if not 0 <= v <= 1:  # also rejects nan
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {text}")
    return v


def _check_search_flags(args: argparse.Namespace) -> None:
    """Refuse ``--search``/``--max-considered-actions`` where they would be ignored (one line, exit 2)."""
    flags = (
        ("--search", args.search),
        ("--max-considered-actions", args.max_considered_actions),
        ("--incumbent", args.incumbent),
        ("--rollout-mix", args.rollout_mix),
        ("--rollout", args.rollout),
        ("--polish-iters", args.polish_iters),
        ("--trees", args.trees),
    )
    given = [flag for flag, value in flags if value is not None]
    if given and args.method != "r2":
        raise CliError(f"{given[0]} applies to --method r2 only (the search guided by a network), not {args.method}")
    if args.rollout is not None and args.rollout_mix == 0:
        raise CliError("--rollout needs roll-outs mixed into the leaf values: --rollout-mix above 0")
    if args.max_considered_actions is not None and args.search is not None:
        if "max_considered_actions" not in SEARCH_SETTINGS[args.search]:
            raise CliError(f"--max-considered-actions applies to --search gumbel, not {args.search}")


def _cmd_generate(args: argparse.Namespace) -> int:
    if args.problem == "tsp":
        from sb3_r2.experiments.tsp_commands import generate_tsp

        return generate_tsp(args)
    if args.dim is None:
        raise CliError("--dim (2 or 3) is required for bin-packing instances")
    cut = args.generator in ("cut", "mixed")
    side = 10 if args.side is None else args.side  # None: not given, which uniform needs
    if cut and side > MAX_ITEM_SIDE:
        raise CliError(f"--side must be at most {MAX_ITEM_SIDE} (the largest item side of an instances file), got {side}")
    if cut and not 1 <= args.n_items <= side**args.dim:
        raise CliError(f"--n-items must be in [1, side**dim = {side**args.dim}], got {args.n_items}")
    if args.generator == "cut" and (args.edge_min is not None or args.edge_max is not None):
        raise CliError("--edge-min and --edge-max apply to --generator uniform or mixed, not cut (which uses --side)")
    if not cut and args.side is not None:
        raise CliError("--side applies to --generator cut or mixed, not uniform (which uses --edge-min and --edge-max)")
    if not cut or args.generator == "mixed":
        if args.edge_min is None or args.edge_max is None:
            raise CliError(f"--generator {args.generator} needs --edge-min and --edge-max (e.g. 2 and 15)")
        if args.edge_min > args.edge_max:
            raise CliError(f"--edge-min must be at most --edge-max, got {args.edge_min} > {args.edge_max}")
        if args.edge_max > MAX_ITEM_SIDE:
            raise CliError(
                f"--edge-max must be at most {MAX_ITEM_SIDE} (the largest item side of an instances file), got {args.edge_max}"
            )
    header = check_generator(args.generator, args.dim, args.n_items, side, args.edge_min, args.edge_max)
    check_writable(args.out)
    rng = np.random.default_rng(args.seed)
    items = generate_set(header, args.dim, args.n_items, args.count, rng)
    # the ids of cut sets are those written before other families existed
    tag = "" if args.generator == "cut" else f"{args.generator}-"
    ids = [f"{args.dim}d-{args.n_items}-{tag}s{args.seed}-{k}" for k in range(args.count)]
    save_instances(args.out, InstanceSet(args.dim, items, ids, generator=header))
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


def _model_line(args: argparse.Namespace, instances: InstanceSet) -> Callable[[SolveOptions], None] | None:
    """What prints, once the method's model has loaded (so an error stays the only line), which model it solves with."""
    if args.method not in MODEL_METHODS:
        return None

    def say(opts: SolveOptions) -> None:
        if opts.model is None:
            return
        line = describe_model_choice(opts.model, instances, given=args.model is not None)
        print(f"sb3-r2 solve: {args.method} uses {line}", file=sys.stderr)

    return say


def _cmd_solve(args: argparse.Namespace) -> int:
    check_jobs(args.jobs)
    _check_search_flags(args)
    part = partial_path(args.out)
    # any --model, even one the method does not read: a path given as a model is not a solutions file
    _refuse_overwriting([("--instances", args.instances)] + ([("--model", args.model)] if args.model else []), args.out)
    from sb3_r2.baselines.tsp.tsplib import is_tsplib_input

    tsplib = is_tsplib_input(args.instances)  # a .tsp file, or a folder of them: TSP instances in TSPLIB's format
    if tsplib and args.problem == "binpack":
        raise CliError(f"--instances {args.instances} is TSPLIB input (.tsp), not a bin-packing instances file")
    problem = args.problem or ("tsp" if tsplib else problem_of(args.instances))
    if args.method not in PROBLEM_METHODS[problem]:
        choices = ", ".join(sorted(PROBLEM_METHODS[problem]))
        raise CliError(f"--method {args.method} is not a {problem} method; choose from {choices}")
    if problem == "tsp":
        if args.polish_iters is not None:
            raise CliError("--polish-iters applies to bin packing only (it polishes a packing), not to TSP instances")
        from sb3_r2.experiments.tsp_commands import solve_tsp

        return solve_tsp(args, options_from_args(args))
    instances = load_instances(args.instances)
    opts = options_from_args(args)
    if args.method in MODEL_METHODS and args.model is None:
        chosen = model_path(args.method, instances.dim, opts, instances)  # no model fits the dim: one line, exit 2
        _refuse_overwriting([(f"the default model of {args.method}", chosen)], args.out)
    with recording_interrupts() as interrupted:
        try:
            progress = not args.quiet and len(instances) > 1
            say = _model_line(args, instances)
            sols, kept = solve_to_file(args.out, instances, args.method, opts, progress=progress, jobs=args.jobs, on_start=say)
        except BaseException as e:
            if is_disk_full(e) and not isinstance(e, DiskFullError):
                left = f"solved instances are kept in {part}, the same command resumes" if os.path.exists(part) else ""
                raise DiskFullError(f"{disk_full_message(e)}; {left or 'nothing was written'}", e.errno) from None
            if not (interrupted or is_interrupt(e)):
                raise
            for sig in STOP_SIGNALS:  # a second Ctrl-C does not cut the message short (the handlers are restored after)
                signal.signal(sig, signal.SIG_IGN)
            if os.path.exists(part):
                line = f"solved instances are kept in {part}, the same command resumes"
            else:  # solve_to_file removed a partial file holding no solution
                line = "no instance was solved, nothing was written"
            print(f"sb3-r2 solve: interrupted; {line}", file=sys.stderr)
            return 128 + (interrupted[0] if interrupted else signal.SIGINT)
    if interrupted:  # it came while the finished solutions were written: they were, whole, so the run succeeded
        print(late_signal_line("solve", interrupted[0], args.out), file=sys.stderr)
    rewards = np.array([score(s) for s in sols])
    used = np.array([utilisation(s) for s in sols])  # from the placements: meaningful where C* cannot be reached
    secs = np.array([s.seconds for s in sols])
    print(
        f"{args.method}: mean reward {rewards.mean():.4f} (± {rewards.std():.4f}), "
        f"utilisation {used.mean():.4f} (± {used.std():.4f}), "
        f"optimal {np.mean(rewards >= 1 - 1e-9):.0%}, {secs.mean():.3f} s per instance"
        f"{f' ({kept} kept from an earlier run)' if kept else ''}; wrote {args.out}"
    )
    if line := bound_summary(sols):  # the CP-SAT methods' proved bounds
        print(f"{args.method}: {line}")
    return 0


class _SubcommandParser(argparse.ArgumentParser):
    """A sub-command's parser; given a :data:`SUBCOMMANDS` ``module``, it imports it (and adds its arguments) only
    when that sub-command is parsed or its help printed, so ``sb3-r2 --help`` and ``generate``/``solve`` do not load
    torch and SB3 (seconds of start-up) for the sub-commands they do not run."""

    def __init__(self, *args: Any, module: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._module = module

    def _load(self) -> None:
        if self._module is not None:
            mod = importlib.import_module(self._module)
            self._module = None
            self.description = (mod.__doc__ or self.description or "").strip().splitlines()[0]
            mod.add_arguments(self)
            self.set_defaults(func=mod.run)

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None) -> Any:
        self._load()
        return super().parse_known_args(args, namespace)

    def format_help(self) -> str:
        self._load()
        return super().format_help()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sb3-r2", description="Ranked Reward (R2) for bin packing: generate instances, solve them, train, benchmark."
    )
    from sb3_r2 import __version__

    parser.add_argument("--version", action="version", version=f"sb3-r2 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_SubcommandParser)

    g = sub.add_parser(
        "generate", help="generate instances (appendix A)", description="Generate an instances file (appendix A)."
    )
    g.add_argument("--problem", choices=PROBLEMS, default="binpack", help="problem family (default: binpack)")
    g.add_argument("--dim", type=int, choices=(2, 3), default=None, help="bin packing: 2 or 3 (required)")
    g.add_argument("--n-items", type=positive_int, required=True, help="items per instance (tsp: cities)")
    g.add_argument(
        "--generator",
        choices=GENERATORS,
        default="cut",
        help="bin packing: cut (appendix A: a square/cube cut into items, a perfect packing exists; the default), "
        "uniform (every edge drawn uniformly in [--edge-min, --edge-max]), mixed (half of each)",
    )
    g.add_argument("--side", type=positive_int, default=None, help="side of the square/cube cut into items (default: 10)")
    g.add_argument("--edge-min", type=positive_int, default=None, help="--generator uniform/mixed: least item edge (>= 1)")
    g.add_argument("--edge-max", type=positive_int, default=None, help="--generator uniform/mixed: largest item edge")
    g.add_argument("--count", type=positive_int, default=100, help="number of instances (default: 100)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", required=True, help="instances file to write")
    g.set_defaults(func=_cmd_generate)

    s = sub.add_parser("solve", help="solve an instances file", description="Solve every instance of a file with one method.")
    s.add_argument("--problem", choices=PROBLEMS, default=None, help="problem family (default: the instances file's)")
    s.add_argument("--method", required=True, choices=sorted(set().union(*PROBLEM_METHODS.values())))
    s.add_argument(
        "--instances", required=True, help="instances file (TSP: also a TSPLIB EUC_2D .tsp file, or a folder of them)"
    )
    s.add_argument("--out", required=True, help="solutions file to write")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    add_solve_options(s)
    # None: the search's default (options_from_args), 300 for PUCT
    s.set_defaults(func=_cmd_solve, simulations=None)

    for name, (module, help_text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_text, description=help_text, module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        # a sub-command's module loads here, with torch and SB3 (seconds): Ctrl-C then is the same one line
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("sb3-r2: interrupted", file=sys.stderr)
        return 130
    try:
        return int(args.func(args) or 0)
    except (InstanceFileError, MissingDependencyError, CliError, FileNotFoundError, ValueError) as e:
        print(f"sb3-r2 {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        if not is_disk_full(e):
            raise
        print(f"sb3-r2 {args.command}: error: {disk_full_message(e)}", file=sys.stderr)  # a full disk: not bad input
        return 1
    except BaseException as e:
        if not is_interrupt(e):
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

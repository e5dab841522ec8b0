"""Reproduce the paper's comparison (sec. 5.2, fig. 4-5, appendix B) on this machine.

``sb3-r2 benchmark --out DIR`` runs every method on generated test sets (default: 100 instances each of 2D
and 3D at 10, 20, 30 and 50 items, cut from a square/cube of side 30, the paper's fig. 5 setting: total area 900,
total volume 27,000; ``--side 10`` gives the runs of earlier versions) and writes, under ``DIR``:

- ``instances/{d}d_{n}.json`` and ``solutions/{d}d_{n}_{method}.json`` (the usual file formats);
- ``models/{d}d_{n}.zip`` and ``.json``: the R2Zero model trained for each size and side without a shipped model
  trained on exactly that cell, warm-started from the nearest shipped model, for ``--train-budget`` CPU seconds
  (default 1200), and its record (moves, games, CPU and wall seconds); ``training.md`` tabulates them;
- ``results.csv``: one row per (dim, items, method, instance) with reward, seconds and flags, for every
  finished cell in ``DIR`` (also those of earlier invocations, so a run done in pieces ends with one table);
- ``results.md``: mean (± std) reward, mean (± std) volume utilisation (items' volume over the bin's, from the
  placements), optimality % and mean seconds per instance;
- ``head_to_head.md``: R2's wins / ties / losses against every other method, instance by instance;
- ``boxplot_{d}d.png`` (like fig. 5) and ``packings_{d}d.png`` (Lego vs R2, like fig. 4) when matplotlib is
  installed.

``settings.json`` records the options that define the cells (:data:`CELL_SETTINGS`); a folder resumed with
other values is refused, as is a ``--count`` other than its instance files'. A finished cell (one solutions
file) is never recomputed, an unfinished one keeps every instance solved so far (``solutions/*.partial.jsonl``)
and solves only the others, and a model's training resumes from its last iteration, so an interrupted run
resumes where it stopped and loses at most the instances in progress. ``--quick`` runs a small version in minutes.
A method that found no feasible packing in time (CP-SAT with ``extra["feasible"] = False``) scores 0, as in
the paper. ``--time-limit match-r2`` gives the time-limited methods (CP-SAT, rectpack, ep-cpsat, r2-cpsat)
the mean time per instance R2 used on the same cell, so they compare at equal wall-clock time; ``ep-time`` is
the extreme-point heuristic given that time (:mod:`sb3_r2.baselines.ep_timed`: wider beams until it is spent).

The full default run is long on a small machine: about 8 hours of solving with ``--jobs 2`` on this
repository's 2-core machine (measured; 3D-50 alone 3.4 h, mostly CP-SAT at R2's time and plain MCTS with its
random roll-outs), plus 6 x 20 minutes of training; see docs/results.md for the measured cells.
``--jobs J`` solves a cell's instances in ``J`` processes (CP-SAT's cells in at most ``cores // workers``,
so ``--jobs 2`` on 2 cores runs CP-SAT one instance at a time with both cores); ``--methods``, ``--sizes``
and ``--count`` cut it down.

``--generator uniform --edge-min A --edge-max B`` (or ``mixed``; :mod:`sb3_r2.experiments.family_flags`) runs the
cells on instances of that family instead (recorded in the instance files, checked on resume). Models trained per
size are cut ones, so a family other than ``cut`` needs ``--train-budget 0`` (the nearest shipped model, one of the
instances' family first) or ``--model``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from dataclasses import replace

import numpy as np

from sb3_r2.baselines import METHODS, PROBLEM_METHODS, SolveOptions, score, utilisation
from sb3_r2.baselines.runner import describe_model_choice, model_path, solve_to_file
from sb3_r2.common.files import write_json_atomic
from sb3_r2.common.workers import check_jobs
from sb3_r2.envs.generator import generate, generate_set, generator_header
from sb3_r2.envs.instances import (
    InstanceSet,
    load_instances,
    load_solutions,
    save_instances,
)
from sb3_r2.experiments.argtypes import non_negative_float, positive_int
from sb3_r2.experiments.cli import add_solve_options, options_from_args
from sb3_r2.experiments.family_flags import add_family_arguments, check_family_training, family_from_args
from sb3_r2.experiments.figures import box_plot, packing_figure, packing_pictures

__all__ = ["add_arguments", "collect_rows", "run", "run_benchmark", "write_head_to_head"]

DEFAULT_METHODS = [
    "random", "lego", "supervised", "ep", "rectpack", "mcts", "r2-net", "r2", "ep-time", "cpsat", "ep-cpsat", "r2-cpsat"
]  # fmt: skip
#: methods that read an R2Zero model: they use the cell's trained model (see ``train_budget``)
USES_R2_MODEL = {"r2", "r2-net", "r2-cpsat"}
#: items per instance of the first shipped R2Zero models (``sb3_r2/models/binpack{d}d_10.zip``, side 10)
SHIPPED_SIZE = 10
TIME_LIMITED = {"cpsat", "ep-cpsat", "r2-cpsat", "rectpack", "ep-time"}
#: methods whose CP-SAT runs ``--workers`` threads: their cells get at most ``cores // workers`` jobs
USES_CPSAT_WORKERS = {"cpsat", "ep-cpsat", "r2-cpsat"}
TWO_D_ONLY = {"rectpack"}
#: side of the generated instances: the paper's fig. 5 (total area 900, volume 27,000); ``--side 10`` for earlier runs
DEFAULT_SIDE = 30
FULL = dict(dims=[2, 3], sizes=[10, 20, 30, 50], count=100, simulations=None, time_limit="match-r2", train_budget=1200.0)
QUICK = dict(dims=[2, 3], sizes=[10], count=5, simulations=32, time_limit="2", train_budget=0.0)


def _cell_seed(seed: int, dim: int, n: int) -> int:
    return seed * 1_000_003 + dim * 1_000 + n


#: the options that define a folder's cells: resuming a folder with other values would mix two experiments
CELL_SETTINGS = ("seed", "side", "simulations", "support", "starts", "beam", "time_limit", "model")
CELL_SETTINGS += ("generator", "edge_min", "edge_max")  # a folder of earlier versions has none of them: cut


def check_settings(out: str, settings: dict) -> None:
    """Record ``settings`` in ``out/settings.json``, or check them against those recorded by an earlier run.

    :raises ValueError: ``out`` holds cells run with other settings.
    """
    path = os.path.join(out, "settings.json")
    if os.path.exists(path):
        with open(path) as f:
            before = json.load(f)
        diff = [k for k in settings if k in before and before[k] != settings[k]]
        if diff:
            was = ", ".join(f"{k}={before[k]!r}" for k in diff)
            now = ", ".join(f"{k}={settings[k]!r}" for k in diff)
            raise ValueError(f"{out} holds cells run with {was}, not {now}: resume it with those or use another --out")
        settings = {**before, **settings}
    write_json_atomic(path, settings)


def test_set(
    out: str, dim: int, n: int, count: int, seed: int, side: int = DEFAULT_SIDE, generator: dict | None = None
) -> InstanceSet:
    """The cell's instances, generated once and then read back (so reruns use the same set).

    :param generator: the family (:func:`sb3_r2.envs.generator.generator_header`); ``None``: cut from side ``side``,
        the sets of earlier versions. A file of another family is refused.
    """
    path = os.path.join(out, "instances", f"{dim}d_{n}.json")
    want = generator if generator is not None else generator_header("cut", side)
    if os.path.exists(path):
        inst = load_instances(path)
        if len(inst) != count:
            raise ValueError(
                f"{path} holds {len(inst)} instances, not --count {count}: its finished cells would be mixed with "
                f"new ones; use --count {len(inst)} or another --out"
            )
        got = inst.generator or {"name": "cut"}
        # a file written before the header existed says only "cut": it is the cut set of its settings
        if any(got.get(k, v) != v for k, v in want.items()):
            raise ValueError(f"{path} holds instances of generator {got}, not {want}: use another --out")
        return inst
    rng = np.random.default_rng(_cell_seed(seed, dim, n))
    if want["name"] == "cut":
        items = [generate(dim, n, side, rng) for _ in range(count)]
    else:
        items = generate_set(want, dim, n, count, rng)
    inst = InstanceSet(dim, items, [f"{dim}d-{n}-{k}" for k in range(count)], generator=want)
    save_instances(path, inst)
    return inst


def run_benchmark(
    out: str,
    *,
    dims: list[int],
    sizes: list[int],
    count: int,
    methods: list[str],
    opts: SolveOptions,
    time_limit: str | None,
    seed: int = 0,
    side: int = DEFAULT_SIDE,
    train_budget: float = 0.0,
    train_clock: str = "cpu",
    train_simulations: int = 32,
    jobs: int = 1,
    progress: bool = True,
    generator: dict | None = None,
) -> list[dict]:
    """Run (or resume) every cell and return the per-instance rows of every finished cell in ``out``
    (:func:`collect_rows`: also those of earlier invocations).

    :param train_budget: seconds of ``train_clock`` to train an R2Zero model for each cell (size and side) without a
        shipped model trained on exactly it (warm-started from the nearest,
        :func:`sb3_r2.experiments.budgeted_training.train_for_size`), used by ``r2``, ``r2-net`` and ``r2-cpsat`` on
        that cell; 0 uses the nearest shipped model (:func:`sb3_r2.r2zero.shipped.nearest_model`) at every size.
        Ignored when ``opts.model`` names a model. Models and their records go to ``out/models/``.
    :param train_clock: ``"cpu"`` or ``"wall"``.
    :param train_simulations: simulations per self-play move while training.
    :param jobs: processes solving a cell's instances side by side (:func:`sb3_r2.baselines.runner.solve_instances`);
        CP-SAT's cells use fewer when ``jobs`` times its workers would exceed the cores (:func:`cell_jobs`).
    :param generator: the instances' family (:func:`sb3_r2.envs.generator.generator_header`); ``None``: cut from
        ``side``. Per-size training (``train_budget``) makes cut models, so another family needs ``train_budget=0``.
    :raises ValueError: another family with per-size training.
    """
    check_family_training(generator, train_budget, opts.model, bool(USES_R2_MODEL & set(methods)))

    for dim in dims:
        for n in sizes:
            inst = test_set(out, dim, n, count, seed, side, generator)
            r2_seconds = None
            model_opts = opts
            if opts.model is None and train_budget > 0 and USES_R2_MODEL & set(methods) and not _shipped_for(dim, n, side):
                model = cell_model(
                    out, dim, n, train_budget, train_clock, train_simulations, seed, side, trust_pickle=opts.trust_pickle
                )
                model_opts = replace(opts, model=model)
            for method in methods:
                if dim == 3 and method in TWO_D_ONLY:
                    continue
                path = os.path.join(out, "solutions", f"{dim}d_{n}_{method}.json")
                sols = None
                if not os.path.exists(path):
                    cell_opts = model_opts if method in USES_R2_MODEL else opts
                    if method in TIME_LIMITED and time_limit is not None:
                        if time_limit == "match-r2":
                            limit = r2_seconds if r2_seconds is not None else 10.0
                        else:
                            limit = float(time_limit)
                        cell_opts = replace(cell_opts, time_limit=max(float(limit), 0.1))
                    if progress and method in USES_R2_MODEL and cell_opts.model is None:
                        chosen = describe_model_choice(model_path(method, dim, cell_opts, inst), inst)
                        print(f"{dim}D-{n} {method}: {chosen}", file=sys.stderr)
                    t0 = time.perf_counter()
                    n_jobs = cell_jobs(method, jobs, opts)
                    sols = solve_to_file(path, inst, method, cell_opts, progress=progress, jobs=n_jobs)[0]
                    if progress:
                        print(f"{dim}D-{n} {method}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
                if method == "r2":
                    sols = sols if sols is not None else load_solutions(path)[2]
                    r2_seconds = float(np.mean([s.seconds for s in sols]))
    return collect_rows(out)


def _shipped_for(dim: int, n: int, side: int) -> bool:
    """Whether a shipped R2Zero model was trained on exactly ``dim``-D, ``n`` items, side ``side``."""
    from sb3_r2.r2zero.shipped import nearest_model

    try:
        got = nearest_model(dim, n_items=n, side=side).trained_on
    except FileNotFoundError:
        return False
    return got.get("n_items") == n and got.get("side") == side


def collect_rows(out: str) -> list[dict]:
    """The rows of every finished cell under ``out/solutions`` (also those of earlier invocations), ordered by
    dim, size and :data:`DEFAULT_METHODS`, so that a run done in pieces ends with one complete table."""
    folder = os.path.join(out, "solutions")
    cells = []
    for name in os.listdir(folder) if os.path.isdir(folder) else []:
        d, n, method = name.removesuffix(".json").split("_", 2) if name.endswith(".json") else ("", "", "")
        if d in ("2d", "3d") and n.isdigit() and method in METHODS:
            order = DEFAULT_METHODS.index(method) if method in DEFAULT_METHODS else len(DEFAULT_METHODS)
            cells.append((int(d[0]), int(n), order, method, os.path.join(folder, name)))
    return [
        {
            "dim": dim,
            "n_items": n,
            "method": method,
            "instance": s.id,
            "reward": score(s),
            "utilisation": utilisation(s),
            "seconds": s.seconds,
            "optimal_proved": bool(s.extra.get("optimal", False)),
        }
        for dim, n, _, method, path in sorted(cells)
        for s in load_solutions(path)[2]
    ]


def cell_jobs(method: str, jobs: int, opts: SolveOptions) -> int:
    """Processes for ``method``'s cells: ``jobs``, except that CP-SAT's cells keep ``jobs x workers`` within the
    machine's cores (with the default workers, all cores, one instance at a time), so that its time limits
    are not shared with other processes."""
    if method not in USES_CPSAT_WORKERS:
        return jobs
    cores = os.cpu_count() or 1
    return max(1, min(jobs, cores // (opts.workers or cores)))


def cell_model(
    out: str,
    dim: int,
    n: int,
    budget: float,
    clock: str,
    simulations: int,
    seed: int,
    side: int,
    *,
    trust_pickle: bool = False,
) -> str:
    """Train (or resume, or reuse) the R2Zero model for ``dim``-D instances of ``n`` items; its path.

    :param trust_pickle: let a warm-start model or checkpoint that needs unpickling load (``--trust-pickle``).
    """
    from sb3_r2.experiments.budgeted_training import train_for_size

    path = os.path.join(out, "models", f"{dim}d_{n}.zip")
    t0 = time.perf_counter()
    rec = train_for_size(
        path,
        dim=dim,
        n_items=n,
        budget_s=budget,
        clock=clock,
        n_simulations=simulations,
        side=side,
        seed=seed,
        trust_pickle=trust_pickle,
    )
    if rec["budget_s"] != budget or rec["clock"] != clock:
        print(
            f"{dim}D-{n}: reusing {path}, trained with a budget of {rec['budget_s']:.0f} {rec['clock']} s "
            f"(not {budget:.0f} {clock} s); delete it to retrain",
            file=sys.stderr,
        )
    if time.perf_counter() - t0 > 1:
        done = f"{rec['moves']} moves, {rec['games']} games in {rec['spent_s']:.0f} {clock} s"
        print(f"{dim}D-{n} model: {done}", file=sys.stderr)
    return path


def write_training_table(out: str) -> str:
    """``out/training.md``: one line per model trained by :func:`cell_model` (empty string when none)."""
    from sb3_r2.experiments.budgeted_training import read_record

    folder = os.path.join(out, "models")
    names = sorted(os.listdir(folder)) if os.path.isdir(folder) else []
    names = [f for f in names if f.endswith(".zip") and ".partial" not in f]
    recs = [r for r in (read_record(os.path.join(folder, f)) for f in names) if r is not None and r.get("done")]
    if not recs:
        return ""
    header = ["dim", "items", "budget", "spent", "wall s", "moves", "games", "simulations", "warm start"]
    body = [
        [f"{r['dim']}D", r["n_items"], f"{r['budget_s']:.0f} {r['clock']} s", f"{r['spent_s']:.0f} s", f"{r['wall_s']:.0f}"]
        + [r["moves"], r["games"], r["n_simulations"], os.path.basename(r["init"])]
        for r in sorted(recs, key=lambda r: (r["dim"], r["n_items"]))
    ]
    return _write_markdown(os.path.join(out, "training.md"), header, body)


def _write_markdown(path: str, header: list[str], body: list[list]) -> str:
    """Write a markdown table to ``path`` and return it."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    table = "\n".join(lines) + "\n"
    with open(path, "w") as f:
        f.write(table)
    return table


def write_tables(out: str, rows: list[dict]) -> str:
    with open(os.path.join(out, "results.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["dim"], r["n_items"], r["method"]), []).append(r)
    body = []
    for (dim, n, method), rs in cells.items():
        rew = np.array([r["reward"] for r in rs])
        used = np.array([r["utilisation"] for r in rs])
        sec = np.array([r["seconds"] for r in rs])
        optimal = f"{100 * np.mean(rew >= 1 - 1e-9):.0f}"
        mean_used = f"{used.mean():.3f} (± {used.std():.3f})"
        body.append([f"{dim}D", n, method, f"{rew.mean():.3f} (± {rew.std():.3f})", mean_used, optimal, f"{sec.mean():.2f}"])
    header = ["dim", "items", "method", "mean reward (± std)", "utilisation (± std)", "optimal %", "seconds / instance"]
    return _write_markdown(os.path.join(out, "results.md"), header, body)


def write_head_to_head(out: str, rows: list[dict], ref: str = "r2") -> str:
    """``out/head_to_head.md``: per cell, ``ref``'s wins / ties / losses against every other method, instance
    by instance (rewards equal within 1e-9 tie); empty string when no cell has ``ref``."""
    reward: dict[tuple, dict[str, float]] = {}
    for r in rows:
        reward.setdefault((r["dim"], r["n_items"], r["method"]), {})[r["instance"]] = r["reward"]
    others = list(dict.fromkeys(r["method"] for r in rows if r["method"] != ref))
    cells = sorted({(d, n) for d, n, m in reward if m == ref})
    if not cells:
        return ""
    body = []
    for d, n in cells:
        mine, line = reward[(d, n, ref)], [f"{d}D-{n}"]
        for m in others:
            theirs = reward.get((d, n, m), {})
            common = [i for i in mine if i in theirs]
            diff = np.array([mine[i] - theirs[i] for i in common])
            wins, losses = int(np.sum(diff > 1e-9)), int(np.sum(diff < -1e-9))
            line.append(f"{wins}/{len(common) - wins - losses}/{losses}" if common else "")
        body.append(line)
    return _write_markdown(os.path.join(out, "head_to_head.md"), ["cell", *others], body)


def write_figures(out: str, rows: list[dict], sizes: list[int], methods: list[str]) -> list[str]:
    """Box plots per dim (fig. 5) and Lego-vs-R2 packing pictures (fig. 4); needs matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
    except ModuleNotFoundError:
        print("matplotlib is not installed: no figures (pip install 'sb3-r2[plot]')", file=sys.stderr)
        return []
    written = []
    for dim in sorted({r["dim"] for r in rows}):
        ms = [m for m in methods if any(r["method"] == m and r["dim"] == dim for r in rows)]
        path = os.path.join(out, f"boxplot_{dim}d.png")
        box_plot(path, rows, dim, sizes, ms, title=f"{dim}D bin packing", width_per_box=1.6, margin=2.0)
        written.append(path)
        pics = packing_pictures(out, dim, sizes[0], ["lego", "r2"])
        if pics:
            path = os.path.join(out, f"packings_{dim}d.png")
            packing_figure(path, [(f"{dim}D-{sizes[0]}", p) for p in pics])
            written.append(path)
    return written


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="benchmark-results", help="output folder (default: benchmark-results)")
    p.add_argument(
        "--quick", action="store_true", help="small version: 5 instances of 2D/3D-10 (at --side), 32 simulations, 2 s limits"
    )
    p.add_argument("--dims", type=int, nargs="+", choices=(2, 3), default=FULL["dims"])
    p.add_argument("--sizes", type=int, nargs="+", default=FULL["sizes"])
    p.add_argument("--count", type=int, default=FULL["count"], help="instances per cell (default: 100)")
    p.add_argument(
        "--side",
        type=positive_int,
        default=DEFAULT_SIDE,
        help=f"side of the square/cube cut into items (default: {DEFAULT_SIDE}, the paper's fig. 5; 10: earlier runs)",
    )
    add_family_arguments(p)
    p.add_argument("--problem", choices=tuple(PROBLEM_METHODS), default="binpack", help="binpack, or tsp (docs/tsp.md)")
    methods = sorted({*METHODS, *PROBLEM_METHODS["tsp"]})
    p.add_argument("--methods", nargs="+", default=DEFAULT_METHODS, choices=methods, metavar="METHOD")
    # --time-limit takes seconds or "match-r2" here
    add_solve_options(
        p,
        time_limit_type=str,
        time_limit_help='seconds per instance for time-limited methods, or "match-r2" (default): R2\'s mean time',
    )
    # multi-start and beam for ep/ep-cpsat: the setting that reaches the strong figures in docs/results.md
    p.set_defaults(time_limit="match-r2", starts=16, beam=16)
    p.add_argument("--no-figures", action="store_true")
    t = p.add_argument_group("per-size R2Zero models (r2, r2-net, r2-cpsat)")
    t.add_argument(
        "--train-budget",
        type=non_negative_float,
        default=FULL["train_budget"],
        help="seconds to train a model for each size without a shipped one, warm-started from the 10-item model "
        "(default: 1200; 0 reuses the 10-item model everywhere; ignored with --model)",
    )
    t.add_argument("--train-clock", choices=("cpu", "wall"), default="cpu", help="what --train-budget counts (default: cpu)")
    t.add_argument("--train-simulations", type=positive_int, default=32, help="simulations per self-play move (default: 32)")


def run(args: argparse.Namespace) -> int:
    check_jobs(args.jobs)
    if args.problem == "tsp":
        from sb3_r2.experiments.tsp_benchmark import run_tsp

        return run_tsp(args, packing_methods=DEFAULT_METHODS, packing_sizes=FULL["sizes"], check_settings=check_settings)
    if unknown := [m for m in args.methods if m not in METHODS]:
        raise ValueError(f"--methods {unknown[0]} is not a bin-packing method (a TSP one: add --problem tsp)")
    if args.quick:
        # --quick shrinks only what the user left at its default
        for k, v in QUICK.items():
            if getattr(args, k) == FULL[k]:
                setattr(args, k, v)
    if 2 not in args.dims and set(args.methods) <= TWO_D_ONLY:
        raise ValueError(f"nothing to run: {', '.join(args.methods)} runs on 2D only; add --dims 2 or other --methods")
    opts = options_from_args(args)
    opts = replace(opts, time_limit=None)
    generator = None
    if args.generator != "cut" or args.edge_min is not None or args.edge_max is not None:
        for dim in args.dims:
            for n in args.sizes:
                generator = family_from_args(args, dim, n, args.side)
    check_family_training(generator, args.train_budget, opts.model, bool(USES_R2_MODEL & set(args.methods)))
    os.makedirs(args.out, exist_ok=True)
    check_settings(args.out, {k: getattr(args, k) for k in CELL_SETTINGS})
    rows = run_benchmark(
        args.out,
        dims=args.dims,
        sizes=args.sizes,
        count=args.count,
        methods=args.methods,
        opts=opts,
        time_limit=args.time_limit,
        seed=args.seed,
        side=args.side,
        train_budget=args.train_budget,
        train_clock=args.train_clock,
        train_simulations=args.train_simulations,
        jobs=args.jobs,
        generator=generator,
    )
    print(write_tables(args.out, rows))
    head_to_head = write_head_to_head(args.out, rows)
    if head_to_head:
        print(f"r2 against each method, wins / ties / losses per instance:\n{head_to_head}")
    training = write_training_table(args.out)
    if training:
        print(training)
    if not args.no_figures:
        sizes = sorted({r["n_items"] for r in rows})
        methods = list(dict.fromkeys(r["method"] for r in rows))
        for path in write_figures(args.out, rows, sizes, methods):
            print(f"wrote {path}")
    return 0

"""The paper's test setting (fig. 5): side 30, i.e. total area 900 / volume 27,000, every method, resumable.

Cells 3D-10/20/30/50 and 2D-10/20/30/50 (``--cells``), ``--count`` instances each (default 100) from the benchmark's
generator and seeds (:func:`sb3_r2.experiments.benchmark.test_set` at side 30: the same sets as
``sb3-r2 benchmark``, and the first ``k`` instances of a 100-instance set are its ``k``-instance set). Methods:

- ``r2``: ``sb3-r2 solve --method r2`` with its defaults (greedy roll-outs, guillotine in 2D and ep in 3D, mixed
  into the leaf values at ``lambda = 0.5``, 64 simulations in 3D and 128 in 2D, the incumbent, the model's PUCT
  search; docs/search_levers.md), with the shipped
  model nearest to the cell, or ``--model-dir``'s;
- ``r2-mix``: ``r2 --rollout-mix 0.5 --simulations 64 --polish-iters 0``: the default from the 100-instance run
  until the 3D polish (the 2D default still, at 128 simulations there: 64 here); not run unless named;
- ``r2-contact``: ``r2 --rollout ep-contact --polish-iters 0`` (3D's better roll-out, 10.7 s per 3D-50 instance);
  not run unless named;
- ``r2-polish``: ``r2 --polish-iters 1000 --simulations 56``: the answer polished by ruin and recreate, the search
  8 simulations short of the default to pay for it (docs/search_levers.md, "Incumbent polishing"); not run unless named;
- ``r2-paper``: ``r2 --rollout-mix 0``: the paper's search, 300 simulations, the network's values alone (and the
  incumbent); not run unless named (44 s per 3D-50 instance);
- ``r2-net``: the same network alone, over the env's full candidate set;
- ``ep-16x16``: ``ep --starts 16 --beam 16``;
- ``ep-time``: ep given R2's (``--reference``'s) mean seconds per instance on the cell (:mod:`sb3_r2.baselines.ep_timed`);
- ``cpsat-time``: CP-SAT given R2's mean seconds per instance (``--workers``, default 1: one core, as R2);
- ``cpsat-10s``: CP-SAT given 10 s per instance (``--workers``), a reference beyond R2's time; not run unless named;
- ``lego``; ``rectpack`` (2D only): the rectpack portfolio with its default 2 s.

Each (cell, method) is one solutions file ``DIR/solutions/{d}d_{n}_{method}.json`` written by
:func:`~sb3_r2.baselines.runner.solve_to_file`, so an interrupted run resumes per instance and a finished file is
never recomputed. The report, ``DIR/side30.md``, has per dim the paper's layout (methods down, item counts across):
mean (± std) reward, optimal % and seconds per instance, then r2's wins / ties / losses against each method;
``--figures`` writes ``side30_{d}d.png`` (box plots, as fig. 5) and ``side30_packings.png`` (R2's packing next
to Lego's on the first instance of the smallest cell of each dim, as fig. 4). Times are wall seconds per
instance as measured by the runner (``--jobs`` processes side by side share the cores).

Example (the preview in docs/results.md)::

    python benchmarks/side30.py --out /work/runs/side30 --count 10 --cells 3d-20 2d-30 --figures docs/figures

``--generator uniform`` runs the same cells on instances without a perfect packing instead (every item edge drawn
uniformly in ``[--edge-min, --edge-max]``, default ``[2, 15]``, a side-30 scale; :mod:`sb3_r2.envs.generator`), in
a folder of its own. On those, 1.0 is out of reach, so the report adds each method's mean volume utilisation (items'
volume over the bin's, from the placements) in a table of its own, below the rewards.

On those instances the optimum is unknown too, so the script also proves a **lower bound** ``C_lb`` on every
instance's cost (:func:`sb3_r2.baselines.cost_bounds.proved_bound`: the least integer bin that passes the volume,
fit and "large items are stacked" tests, raised by CP-SAT refuting the cheapest such bins within ``--bound-time``
deterministic seconds, one worker), kept per cell in ``DIR/bounds/{d}d_{n}.json`` (resumable). The report adds the
reward's upper bound ``C*/C_lb`` and each method's mean gap to it, ``1 - C_lb/C`` (how much cost any method could
still save at most), with a method's ``cpsat`` bounds joining where it ran. A packing cheaper than the bound would be
a bug: the run stops on it.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from dataclasses import replace

import numpy as np

from sb3_r2.baselines import SolveOptions, score, utilisation
from sb3_r2.baselines.cost_bounds import DEFAULT_BOUND_TIME, bounds_to_file
from sb3_r2.baselines.runner import solve_to_file
from sb3_r2.envs.costs import ideal_cost, packing_cost, total_volume
from sb3_r2.envs.generator import check_generator, generator_header
from sb3_r2.envs.instances import load_solutions
from sb3_r2.experiments.benchmark import test_set
from sb3_r2.experiments.figures import box_plot, packing_figure, packing_pictures

SIDE = 30
#: edges of ``--generator uniform`` by default (issue #30's side-30 scale): an item's expected volume is 1028.5 in 3D
#: (the mean of k**3 over 2..15), so 30 items fill about a 31-cube; its expected area is 88.5 in 2D
EDGES = (2, 15)
CELLS = ["3d-10", "3d-20", "3d-30", "3d-50", "2d-10", "2d-20", "2d-30", "2d-50"]
#: label -> (method, options over SolveOptions(), whether it gets R2's time)
METHODS: dict[str, tuple[str, dict, bool]] = {
    "r2": ("r2", {}, False),
    "r2-mix": ("r2", {"rollout_mix": 0.5, "simulations": 64, "polish_iters": 0}, False),
    "r2-paper": ("r2", {"rollout_mix": 0.0}, False),
    "r2-contact": ("r2", {"rollout": "ep-contact", "polish_iters": 0}, False),
    "r2-polish": ("r2", {"polish_iters": 1000, "simulations": 56}, False),
    "r2-net": ("r2-net", {}, False),
    "ep-16x16": ("ep", {"starts": 16, "beam": 16}, False),
    "ep-time": ("ep-time", {"starts": 16, "beam": 16}, True),
    "cpsat-time": ("cpsat", {}, True),
    "cpsat-10s": ("cpsat", {"time_limit": 10.0}, False),
    "lego": ("lego", {}, False),
    "rectpack": ("rectpack", {}, False),
}
TWO_D_ONLY = {"rectpack"}
#: run only when named in --methods
NOT_BY_DEFAULT = ("r2-mix", "r2-paper", "r2-contact", "r2-polish", "cpsat-10s")


def _cell(name: str) -> tuple[int, int]:
    d, n = name.lower().split("-")
    if d not in ("2d", "3d") or not n.isdigit():
        raise argparse.ArgumentTypeError(f"a cell is like 3d-20, got {name!r}")
    return int(d[0]), int(n)


def _model(model_dir: str | None, dim: int, n: int) -> str | None:
    """``--model-dir``'s ``binpack{dim}d_{n}_s30.zip`` when it exists; otherwise ``None`` (the nearest shipped)."""
    if model_dir is None:
        return None
    path = os.path.join(model_dir, f"binpack{dim}d_{n}_s{SIDE}.zip")
    return path if os.path.exists(path) else None


def _generator(args: argparse.Namespace) -> dict | None:
    """The instance family of ``--generator`` (``None``: the cut sets of side 30, as before the flag existed)."""
    if args.generator == "cut":
        return None
    return generator_header("uniform", edge_min=args.edge_min, edge_max=args.edge_max)


def _bound_time(args: argparse.Namespace) -> float | None:
    """``--bound-time``, or its default: :data:`~sb3_r2.baselines.cost_bounds.DEFAULT_BOUND_TIME` on ``--generator
    uniform``, no bound on the cut sets (their ideal square/cube is reachable, the bound says nothing more)."""
    if args.bound_time is not None:
        return args.bound_time
    return DEFAULT_BOUND_TIME if args.generator == "uniform" else None


def add_bounds(rows: list[dict], inst, bounds: dict[str, dict], solutions: dict[str, dict]) -> None:
    """Give each row of ``inst``'s cell its instance's ``lower_bound`` (the proved one, or a CP-SAT solution's
    ``bound`` where higher) and the reward's upper bound ``reward_bound = C*/C_lb``, in place.

    :param solutions: per method, ``{instance id: Solution}`` of the cell.
    :raises RuntimeError: a feasible packing costs less than its instance's bound (a bug in a bound or a method).
    """
    lbs = {iid: float(b["bound"]) for iid, b in bounds.items()}
    for sols in solutions.values():
        for iid, s in sols.items():
            if s.extra.get("bound") is not None and iid in lbs:
                lbs[iid] = max(lbs[iid], math.ceil(float(s.extra["bound"]) - 1e-9))  # costs are integers
    for label, sols in solutions.items():
        for iid, s in sols.items():
            cost = packing_cost(s.positions, s.sizes)
            if iid in lbs and score(s) > 0 and cost < lbs[iid] - 1e-9:
                raise RuntimeError(f"{label} packs {iid} at cost {cost}, below its proved bound {lbs[iid]}")
    ideal = {iid: ideal_cost(total_volume(items), inst.dim) for iid, items in zip(inst.ids, inst.items)}
    for r in rows:
        if r["dim"] == inst.dim and r["instance"] in lbs:
            r["lower_bound"] = lbs[r["instance"]]
            r["reward_bound"] = ideal[r["instance"]] / lbs[r["instance"]]
            r["bins_refuted"] = int(bounds[r["instance"]].get("bins_refuted", 0))


def run_cells(args: argparse.Namespace) -> list[dict]:
    """Solve every (cell, method) not yet finished, then bound every instance's cost (:func:`_bound_time`); the
    per-instance rows of every finished (cell, method)."""
    rows = []
    bound_time = _bound_time(args)
    for dim, n in args.cells:
        inst = test_set(args.out, dim, n, args.count, args.seed, SIDE, _generator(args))
        r2_seconds = None
        first, cell_sols = len(rows), {}
        for label in args.methods:
            method, extra, timed = METHODS[label]
            if dim == 3 and label in TWO_D_ONLY:
                continue
            path = os.path.join(args.out, "solutions", f"{dim}d_{n}_{label}.json")
            if not os.path.exists(path):
                opts = replace(SolveOptions(workers=args.workers, seed=args.seed), **extra)
                if method in ("r2", "r2-net"):
                    opts = replace(opts, model=_model(args.model_dir, dim, n))
                if timed:
                    if r2_seconds is None:
                        raise SystemExit(
                            f"side30.py: {label} on {dim}D-{n} needs {args.reference}'s time: put {args.reference} before "
                            "it in --methods"
                        )
                    opts = replace(opts, time_limit=r2_seconds)
                t0 = time.perf_counter()
                solve_to_file(path, inst, method, opts, progress=not args.quiet, jobs=args.jobs)
                print(f"{dim}D-{n} {label}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            sols = load_solutions(path)[2]
            cell_sols[label] = {s.id: s for s in sols}
            if label == args.reference:
                r2_seconds = max(0.1, float(np.mean([s.seconds for s in sols])))
            rows += [
                {"dim": dim, "n_items": n, "method": label, "instance": s.id, "reward": score(s), "seconds": s.seconds}
                | {"utilisation": utilisation(s)}
                for s in sols
            ]
        if bound_time is not None:
            t0 = time.process_time()
            bounds = bounds_to_file(os.path.join(args.out, "bounds", f"{dim}d_{n}.json"), inst, bound_time)
            print(f"{dim}D-{n} bounds: {time.process_time() - t0:.0f} CPU s", file=sys.stderr, flush=True)
            add_bounds(rows[first:], inst, bounds, cell_sols)
    return rows


def stored_rows(path: str, rows: list[dict]) -> list[dict]:
    """The rows of ``path`` (a ``results.csv`` of this script) on the cells and instances of ``rows``, as numbers;
    a method ``rows`` holds too is renamed ``METHOD@stored``, so that the report sets the two runs side by side."""
    played = {(r["dim"], r["n_items"], r["method"]) for r in rows}
    instances = {(r["dim"], r["n_items"], r["instance"]) for r in rows}
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            dim, n = int(r["dim"]), int(r["n_items"])
            if (dim, n, r["instance"]) not in instances:
                continue
            method = r["method"] + ("@stored" if (dim, n, r["method"]) in played else "")
            row = {"dim": dim, "n_items": n, "method": method, "instance": r["instance"], "reward": float(r["reward"])}
            row["seconds"] = float(r["seconds"])
            if r.get("utilisation") not in (None, ""):
                row["utilisation"] = float(r["utilisation"])
            out.append(row)
    return out


def _wins(mine: dict[str, float], theirs: dict[str, float]) -> str:
    common = [i for i in mine if i in theirs]
    diff = np.array([mine[i] - theirs[i] for i in common])
    wins, losses = int(np.sum(diff > 1e-9)), int(np.sum(diff < -1e-9))
    return f"{wins}/{len(common) - wins - losses}/{losses}" if common else ""


def report(rows: list[dict], count: int, reference: str = "r2", generator: dict | None = None) -> str:
    """Per dim: mean (± std), optimal % and s/instance per method and size, then ``reference``'s wins / ties /
    losses; where the rows hold ``"utilisation"``, a table of the mean (± std) volume utilisation too.

    :param generator: the instances' family, for the headings (``None``: cut from side 30)."""
    cells: dict[tuple, dict[str, tuple[float, float]]] = {}
    for r in rows:
        cells.setdefault((r["dim"], r["n_items"], r["method"]), {})[r["instance"]] = (r["reward"], r["seconds"])
    lines = []
    for dim in sorted({r["dim"] for r in rows}, reverse=True):
        sizes = sorted({n for d, n, _ in cells if d == dim})
        held = {m for d, _, m in cells if d == dim}
        methods = [m for m in METHODS if m in held] + sorted(held - set(METHODS))  # then --stored's renamed rows
        if generator is None or generator.get("name") == "cut":
            lines += [f"### {dim}D, side {SIDE} (total {'volume 27,000' if dim == 3 else 'area 900'})", ""]
        else:
            lo, hi = generator.get("edge_min"), generator.get("edge_max")
            lines += [f"### {dim}D, {generator['name']} item edges in [{lo}, {hi}] (no perfect packing known)", ""]
        lines += ["mean reward (± std) · optimal % · seconds per instance", ""]
        lines += ["| method | " + " | ".join(f"{n} items" for n in sizes) + " |", "|---" * (len(sizes) + 1) + "|"]
        for m in methods:
            out = []
            for n in sizes:
                got = cells.get((dim, n, m))
                if not got:
                    out.append("")
                    continue
                rew = np.array([v[0] for v in got.values()])
                sec = np.mean([v[1] for v in got.values()])
                out.append(f"{rew.mean():.3f} (± {rew.std():.3f}) · {100 * np.mean(rew >= 1 - 1e-9):.0f}% · {sec:.2f} s")
            lines.append(f"| {m} | " + " | ".join(out) + " |")
        if any("utilisation" in r for r in rows if r["dim"] == dim):
            lines += _utilisation_table(rows, dim, sizes, methods)
        if any("reward_bound" in r for r in rows if r["dim"] == dim):
            lines += _bound_table(rows, dim, sizes, methods)
        lines += ["", f"{reference} against each method, wins / ties / losses per instance", ""]
        header = f"| {reference} against | " + " | ".join(f"{n} items" for n in sizes) + " |"
        lines += [header, "|---" * (len(sizes) + 1) + "|"]
        for m in methods:
            if m == reference:
                continue
            out = []
            for n in sizes:
                mine, theirs = cells.get((dim, n, reference), {}), cells.get((dim, n, m), {})
                out.append(_wins({k: v[0] for k, v in mine.items()}, {k: v[0] for k, v in theirs.items()}))
            lines.append(f"| {m} | " + " | ".join(out) + " |")
        counts = sorted({len(v) for (d, _, _), v in cells.items() if d == dim})
        lines += ["", f"instances per cell: {', '.join(map(str, counts))} (of --count {count})", ""]
    return "\n".join(lines)


def _utilisation_table(rows: list[dict], dim: int, sizes: list[int], methods: list[str]) -> list[str]:
    """Lines of the table of mean (± std) volume utilisation per method and size."""
    got: dict[tuple, list[float]] = {}
    for r in rows:
        if r["dim"] == dim and "utilisation" in r:
            got.setdefault((r["n_items"], r["method"]), []).append(r["utilisation"])
    lines = ["", "mean volume utilisation (± std): items' volume over the bin's, from the placements", ""]
    lines += ["| method | " + " | ".join(f"{n} items" for n in sizes) + " |", "|---" * (len(sizes) + 1) + "|"]
    for m in [m for m in methods if any((n, m) in got for n in sizes)]:  # --stored rows may hold none
        cells = [np.array(got[(n, m)]) if (n, m) in got else None for n in sizes]
        lines.append(f"| {m} | " + " | ".join("" if u is None else f"{u.mean():.3f} (± {u.std():.3f})" for u in cells) + " |")
    return lines


def _bound_table(rows: list[dict], dim: int, sizes: list[int], methods: list[str]) -> list[str]:
    """Lines of the table of the reward's upper bound ``C*/C_lb`` per size and of each method's mean gap to it."""
    ub: dict[int, dict[str, float]] = {}
    refuted: dict[int, dict[str, int]] = {}
    gaps: dict[tuple, list[float]] = {}
    for r in rows:
        if r["dim"] == dim and "reward_bound" in r:
            ub.setdefault(r["n_items"], {})[r["instance"]] = r["reward_bound"]
            refuted.setdefault(r["n_items"], {})[r["instance"]] = int(r.get("bins_refuted", 0))
            # 1 - C_lb/C for a packing; 1 for a solver's fallback (reward 0)
            gaps.setdefault((r["n_items"], r["method"]), []).append(1.0 - r["reward"] / r["reward_bound"])
    lines = ["", "lower bound: mean (± std) upper bound `C*/C_lb` on the reward, then each method's mean gap "
             "`1 - C_lb/C` to the bound (± std) · instances at the bound", ""]
    lines += ["| | " + " | ".join(f"{n} items" for n in sizes) + " |", "|---" * (len(sizes) + 1) + "|"]
    cells = []
    for n in sizes:
        u = np.array(list(ub.get(n, {}).values()))
        cells.append(f"{u.mean():.3f} (± {u.std():.3f}), {len(u)} instances" if len(u) else "")
    lines.append("| `C*/C_lb` | " + " | ".join(cells) + " |")
    cells = []
    for n in sizes:
        k = list(refuted.get(n, {}).values())
        cells.append(f"{sum(k)} on {sum(v > 0 for v in k)} instances" if k else "")
    lines.append("| bins CP-SAT refuted | " + " | ".join(cells) + " |")
    for m in [m for m in methods if any((n, m) in gaps for n in sizes)]:
        out = []
        for n in sizes:
            g = np.array(gaps.get((n, m), []))
            out.append(f"{g.mean():.3f} (± {g.std():.3f}) · {int(np.sum(g <= 1e-9))}" if len(g) else "")
        lines.append(f"| {m} | " + " | ".join(out) + " |")
    return lines


def figures(out: str, rows: list[dict], folder: str) -> list[str]:
    """``side30_{d}d.png`` (box plots per size and method, fig. 5) and ``side30_packings.png`` (R2 next to Lego)."""
    import matplotlib

    matplotlib.use("Agg")

    os.makedirs(folder, exist_ok=True)
    written = []
    for dim in sorted({r["dim"] for r in rows}):
        sizes = sorted({r["n_items"] for r in rows if r["dim"] == dim})
        ms = [m for m in METHODS if any(r["method"] == m and r["dim"] == dim for r in rows)]
        path = os.path.join(folder, f"side30_{dim}d.png")
        box_plot(path, rows, dim, sizes, ms, title=f"{dim}D bin packing, side {SIDE}", width_per_box=1.4, margin=2.5)
        written.append(path)
    panels = []
    for dim in sorted({r["dim"] for r in rows}):
        n = min(r["n_items"] for r in rows if r["dim"] == dim)
        panels += [(f"{dim}D-{n}", p) for p in packing_pictures(out, dim, n, ["lego", "r2"])]
    if panels:
        path = os.path.join(folder, "side30_packings.png")
        packing_figure(path, panels)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="results folder (instances/, solutions/, results.csv, side30.md)")
    p.add_argument("--count", type=int, default=100, help="instances per cell (default: 100)")
    p.add_argument("--cells", type=_cell, nargs="+", default=[_cell(c) for c in CELLS], help="e.g. 3d-20 2d-30")
    p.add_argument(
        "--methods",
        nargs="+",
        choices=list(METHODS),
        default=[m for m in METHODS if m not in NOT_BY_DEFAULT],
        help=f"in this order (default: all but {', '.join(NOT_BY_DEFAULT)})",
    )
    p.add_argument(
        "--reference", choices=list(METHODS), default="r2", help="the method whose time the timed methods get and whose "
        "wins are counted (default: r2)"
    )
    p.add_argument(
        "--generator",
        choices=("cut", "uniform"),
        default="cut",
        help="instances: cut from a side-30 square/cube (default), or uniform edges in [--edge-min, --edge-max]",
    )
    p.add_argument("--edge-min", type=int, default=EDGES[0], help=f"--generator uniform: least edge (default: {EDGES[0]})")
    p.add_argument("--edge-max", type=int, default=EDGES[1], help=f"--generator uniform: largest edge (default: {EDGES[1]})")
    p.add_argument(
        "--bound-time",
        type=float,
        default=None,
        help="CP-SAT's deterministic seconds per instance for the cost's lower bound, 0: the combinatorial bound alone "
        f"(default: {DEFAULT_BOUND_TIME} with --generator uniform, no bound on cut instances)",
    )
    p.add_argument("--seed", type=int, default=0, help="the benchmark's --seed (default: 0)")
    p.add_argument("--workers", type=int, default=1, help="CP-SAT workers (default: 1, one core as R2)")
    p.add_argument("--jobs", type=int, default=1, help="instances solved side by side (default: 1)")
    p.add_argument("--model-dir", default=None, help="use binpack{d}d_{n}_s30.zip from here where it exists")
    p.add_argument("--figures", default=None, help="folder for side30_{d}d.png and side30_packings.png")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--stored",
        default=None,
        help="a results.csv of an earlier run on the same sets (e.g. docs/results/side30.csv): its rows of this run's "
        "cells join the report, a method this run also played as METHOD@stored",
    )
    args = p.parse_args(argv)
    if args.bound_time is not None and not (0 <= args.bound_time < float("inf")):
        p.error(f"--bound-time must be a number >= 0, got {args.bound_time}")
    if args.generator == "uniform":
        try:
            check_generator("uniform", 2, 1, edge_min=args.edge_min, edge_max=args.edge_max)
        except ValueError as e:
            p.error(str(e))
    rows = run_cells(args)
    if not rows:
        return 0
    if args.stored:
        rows += stored_rows(args.stored, rows)
    with open(os.path.join(args.out, "results.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    text = report(rows, args.count, args.reference, _generator(args))
    with open(os.path.join(args.out, "side30.md"), "w") as f:
        f.write(text)
    print(text)
    if args.figures:
        for path in figures(args.out, rows, args.figures):
            print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

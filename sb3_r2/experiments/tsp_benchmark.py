"""``sb3-r2 benchmark --problem tsp``: every TSP method on generated instances, the tables of the bin-packing
benchmark (:mod:`sb3_r2.experiments.benchmark`) in the TSP's terms.

For each ``--sizes`` cell of ``n`` cities it writes, under ``--out``:

- ``instances/tsp_{n}.json``: ``--count`` instances drawn exactly as ``sb3-r2 generate --problem tsp --n-items n
  --count C --seed S`` draws them (the sets of ``benchmarks/tsp_results.py`` and docs/tsp.md at seed 0);
- ``solutions/tsp_{n}_{method}.json``: each method's tours (:func:`~sb3_r2.baselines.tsp.runner.solve_tsp_to_file`:
  ``--jobs`` processes, every tour checked, the partial file an interrupted cell resumes from);
- ``tsp_results.csv``: one row per (cities, method, instance): length, gap to the best tour any method of the folder
  found on that instance, seconds;
- ``tsp_results.md``: mean (± std) length, mean gap to the best found, the share of instances where the method found
  that best tour, mean seconds per instance (the packing table's reward, optimality and seconds columns);
- ``tsp_head_to_head.md``: R2's wins / ties / losses against every other method, instance by instance (shorter wins).

As for bin packing, a finished cell is never recomputed and an interrupted one keeps its solved instances; the
tables hold every finished cell of the folder. ``ortools`` is the time-limited method: ``--time-limit match-r2`` (the
default) gives it R2's mean seconds per instance on the same cell (10 s when ``r2`` does not run before it). The TSP
cells use the shipped TSP models (``--model`` to choose another); no model is trained per size.
"""

from __future__ import annotations

import csv
import os
import sys
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.tsp import TSP_METHODS
from sb3_r2.baselines.tsp.runner import solve_tsp_to_file
from sb3_r2.envs.tsp import TSPInstanceSet, generate_coords, load_tsp_instances, load_tsp_solutions, save_tsp_instances

__all__ = [
    "TSP_DEFAULT_METHODS",
    "TSP_SIZES",
    "collect_tsp_rows",
    "run_tsp_benchmark",
    "tsp_test_set",
    "write_tsp_head_to_head",
    "write_tsp_tables",
]

#: the methods of a TSP benchmark by default, in table order (``r2`` before ``ortools``, which may take its time)
TSP_DEFAULT_METHODS = ["nearest", "insertion", "2opt", "r2-net", "r2", "ortools"]
#: the cells of a TSP benchmark by default: the sizes of the shipped TSP models
TSP_SIZES = [20, 50]
#: the time-limited TSP method (``--time-limit``)
TSP_TIME_LIMITED = {"ortools"}
#: seconds OR-Tools gets under ``match-r2`` when no ``r2`` cell ran before it
FALLBACK_TIME_LIMIT = 10.0
#: lengths within this relative tolerance are ties (the same tour found by two methods, summed in another order)
TIE = 1e-9


def tsp_test_set(out: str, n: int, count: int, seed: int) -> TSPInstanceSet:
    """The cell's instances, generated once and then read back (so reruns use the same set).

    :raises ValueError: the file holds another number of instances than ``count``.
    """
    path = os.path.join(out, "instances", f"tsp_{n}.json")
    if os.path.exists(path):
        inst = load_tsp_instances(path)
        if len(inst) != count:
            raise ValueError(
                f"{path} holds {len(inst)} instances, not --count {count}: its finished cells would be mixed with "
                f"new ones; use --count {len(inst)} or another --out"
            )
        return inst
    rng = np.random.default_rng(seed)
    inst = TSPInstanceSet([generate_coords(n, rng) for _ in range(count)], [f"tsp-{n}-s{seed}-{k}" for k in range(count)])
    save_tsp_instances(path, inst)
    return inst


def run_tsp_benchmark(
    out: str,
    *,
    sizes: list[int],
    count: int,
    methods: list[str],
    opts: SolveOptions,
    time_limit: str | None,
    seed: int = 0,
    jobs: int = 1,
    progress: bool = True,
) -> list[dict]:
    """Run (or resume) every TSP cell and return the rows of every finished TSP cell in ``out``
    (:func:`collect_tsp_rows`).

    :param time_limit: seconds for ``ortools``, ``"match-r2"`` (R2's mean seconds on the cell), or ``None`` (its
        default, 1 s).
    :param jobs: processes solving a cell's instances side by side.
    :raises ValueError: a method that is not a TSP method.
    """
    _check_methods(methods)
    os.makedirs(os.path.join(out, "solutions"), exist_ok=True)
    for n in sizes:
        inst = tsp_test_set(out, n, count, seed)
        r2_seconds = None
        for method in methods:
            path = os.path.join(out, "solutions", f"tsp_{n}_{method}.json")
            if not os.path.exists(path):
                cell_opts = opts
                if method in TSP_TIME_LIMITED and time_limit is not None:
                    if time_limit == "match-r2":
                        limit = r2_seconds if r2_seconds is not None else FALLBACK_TIME_LIMIT
                    else:
                        limit = float(time_limit)
                    cell_opts = replace(opts, time_limit=max(float(limit), 0.1))
                t0 = time.perf_counter()
                solve_tsp_to_file(path, inst, method, cell_opts, progress=progress, jobs=jobs)
                if progress:
                    print(f"TSP-{n} {method}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
            if method == "r2":
                r2_seconds = float(np.mean([s.seconds for s in load_tsp_solutions(path)[1]]))
    return collect_tsp_rows(out)


def _check_methods(methods: list[str]) -> None:
    unknown = [m for m in methods if m not in TSP_METHODS]
    if unknown:
        raise ValueError(f"--methods {unknown[0]} is not a TSP method; choose from {', '.join(sorted(TSP_METHODS))}")


def collect_tsp_rows(out: str) -> list[dict]:
    """The rows of every finished TSP cell under ``out/solutions`` (``tsp_{n}_{method}.json``), ordered by cities and
    :data:`TSP_DEFAULT_METHODS`, each with its gap to the best tour any of the folder's methods found on its instance."""
    folder = os.path.join(out, "solutions")
    cells = []
    for name in os.listdir(folder) if os.path.isdir(folder) else []:
        parts = name.removesuffix(".json").split("_", 2) if name.endswith(".json") else []
        if len(parts) == 3 and parts[0] == "tsp" and parts[1].isdigit() and parts[2] in TSP_METHODS:
            method = parts[2]
            order = TSP_DEFAULT_METHODS.index(method) if method in TSP_DEFAULT_METHODS else len(TSP_DEFAULT_METHODS)
            cells.append((int(parts[1]), order, method, os.path.join(folder, name)))
    rows = [
        {"problem": "tsp", "n_cities": n, "method": method, "instance": s.id, "length": s.length, "seconds": s.seconds}
        for n, _, method, path in sorted(cells)
        for s in load_tsp_solutions(path)[1]
    ]
    best: dict[tuple[int, str], float] = {}
    for r in rows:
        key = (r["n_cities"], r["instance"])
        best[key] = min(best.get(key, np.inf), r["length"])
    for r in rows:
        ref = best[(r["n_cities"], r["instance"])]
        r["gap_to_best"] = r["length"] / ref - 1 if ref > 0 else 0.0
    return rows


def _write_markdown(path: str, header: list[str], body: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    table = "\n".join(lines) + "\n"
    with open(path, "w") as f:
        f.write(table)
    return table


def write_tsp_tables(out: str, rows: list[dict]) -> str:
    """``tsp_results.csv`` (every row) and ``tsp_results.md`` (one line per cell and method); the markdown table."""
    with open(os.path.join(out, "tsp_results.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["n_cities"], r["method"]), []).append(r)
    body = []
    for (n, method), rs in cells.items():
        length = np.array([r["length"] for r in rs])
        gap = np.array([r["gap_to_best"] for r in rs])
        sec = np.array([r["seconds"] for r in rs])
        body.append(
            [
                f"TSP-{n}",
                method,
                len(rs),
                f"{length.mean():.4f} (± {length.std():.4f})",
                f"{100 * gap.mean():.2f}%",
                f"{100 * np.mean(gap <= TIE):.0f}",
                f"{sec.mean():.3f}",
            ]
        )
    header = [
        "cell",
        "method",
        "instances",
        "mean length (± std)",
        "mean gap to best found",
        "best found %",
        "seconds / instance",
    ]
    return _write_markdown(os.path.join(out, "tsp_results.md"), header, body)


def write_tsp_head_to_head(out: str, rows: list[dict], ref: str = "r2") -> str:
    """``tsp_head_to_head.md``: per cell, ``ref``'s wins / ties / losses (shorter wins; lengths within :data:`TIE`
    relative tie) against every other method, on the instances both solved; empty string when no cell has ``ref``."""
    length: dict[tuple, dict[str, float]] = {}
    for r in rows:
        length.setdefault((r["n_cities"], r["method"]), {})[r["instance"]] = r["length"]
    others = list(dict.fromkeys(r["method"] for r in rows if r["method"] != ref))
    cells = sorted({n for n, m in length if m == ref})
    if not cells:
        return ""
    body = []
    for n in cells:
        mine, line = length[(n, ref)], [f"TSP-{n}"]
        for m in others:
            theirs = length.get((n, m), {})
            common = [i for i in mine if i in theirs]
            rel = np.array([(theirs[i] - mine[i]) / max(theirs[i], mine[i]) for i in common])
            wins, losses = int(np.sum(rel > TIE)), int(np.sum(rel < -TIE))
            line.append(f"{wins}/{len(common) - wins - losses}/{losses}" if common else "")
        body.append(line)
    return _write_markdown(os.path.join(out, "tsp_head_to_head.md"), ["cell", *others], body)


def run_tsp(args, *, packing_methods: list[str], packing_sizes: list[int], check_settings: Callable[[str, dict], None]) -> int:
    """``sb3-r2 benchmark --problem tsp``: the TSP cells of ``args`` (the benchmark's flags; ``--methods`` and
    ``--sizes`` left at the bin-packing defaults, ``packing_methods`` and ``packing_sizes``, take the TSP ones;
    ``--quick``: 5 instances of TSP-10 and OR-Tools at 2 s), then its tables, printed.

    :param check_settings: the benchmark's check of a folder's recorded settings
        (:func:`sb3_r2.experiments.benchmark.check_settings`; passed in, so that neither module imports the other).
    """
    from sb3_r2.experiments.cli import options_from_args

    methods = TSP_DEFAULT_METHODS if args.methods == packing_methods else args.methods
    _check_methods(methods)  # before the folder is made
    packing_only = (("--generator", args.generator != "cut"), ("--edge-min", args.edge_min is not None))
    packing_only += (("--edge-max", args.edge_max is not None), ("--dims", args.dims != [2, 3]))
    given = [flag for flag, is_given in packing_only if is_given]
    if given:
        raise ValueError(f"{given[0]} applies to bin packing only, not --problem tsp")
    sizes = args.sizes if args.sizes != packing_sizes else ([10] if args.quick else TSP_SIZES)
    count = 5 if args.quick and args.count == 100 else args.count
    time_limit = "2" if args.quick and args.time_limit == "match-r2" else args.time_limit
    if time_limit not in (None, "match-r2"):
        try:
            ok = float(time_limit) > 0
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f'--time-limit must be a positive number of seconds or "match-r2", got {time_limit!r}')
    opts = replace(options_from_args(args), time_limit=None)
    os.makedirs(args.out, exist_ok=True)
    settings = {"problem": "tsp", "seed": args.seed, "simulations": args.simulations, "model": args.model}
    check_settings(args.out, {**settings, "tsp_time_limit": time_limit})
    rows = run_tsp_benchmark(
        args.out, sizes=sizes, count=count, methods=methods, opts=opts, time_limit=time_limit, seed=args.seed, jobs=args.jobs
    )
    print(write_tsp_tables(args.out, rows))
    head_to_head = write_tsp_head_to_head(args.out, rows)
    if head_to_head:
        print(f"r2 against each method, wins / ties / losses per instance (shorter wins):\n{head_to_head}")
    return 0

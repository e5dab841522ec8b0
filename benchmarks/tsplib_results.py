"""Every TSP method on the TSPLIB set of ``benchmarks/data/tsplib`` (twelve EUC_2D instances of 51 to 100 cities):
the gap of each tour to the published optimum in TSPLIB's metric (``nint`` of each edge on the original coordinates,
:func:`sb3_r2.baselines.tsp.tsplib.tsplib_length`) and the process CPU seconds per instance (the machine may be
shared: compare CPU seconds, not wall seconds). The "TSPLIB" section of docs/tsp.md.

Every method solves the instances scaled into the unit square, as ``sb3-r2 solve --problem tsp --instances
benchmarks/data/tsplib`` does, one at a time in this process through
:func:`sb3_r2.baselines.tsp.runner.solve_tsp_instance` (every tour checked, its length recomputed). ``2opt-every-start``
is the control of docs/tsp.md: 2-opt from the nearest-neighbour tour of every start city, the best kept.

    python benchmarks/tsplib_results.py
    python benchmarks/tsplib_results.py --arms nearest 2opt --out-dir /tmp/tsplib

Outputs in ``--out-dir`` (default ``docs/results/tsp``): ``tsplib_{label}.json`` per method (a file already there for
the same instances is read instead of solving again, so a killed run resumes at the next method) and ``tsplib.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tsp_results import run_arm  # noqa: E402

from sb3_r2.baselines import SolveOptions  # noqa: E402
from sb3_r2.baselines.tsp import rotate_to_start  # noqa: E402
from sb3_r2.baselines.tsp.local_search import polish  # noqa: E402
from sb3_r2.baselines.tsp.multi_start import start_permutation  # noqa: E402
from sb3_r2.baselines.tsp.tsplib import load_tsplib  # noqa: E402
from sb3_r2.envs.tsp import (  # noqa: E402
    TSPInstanceSet,
    TSPSolution,
    check_tour,
    distance_matrix,
    load_tsp_solutions,
    save_tsp_solutions,
    tour_length,
)
from sb3_r2.envs.tsp.env import nearest_neighbour_tour  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: label -> (method, options beyond the defaults); "2opt-every-start" is the control, not a solve method
ARMS: dict[str, tuple[str, dict]] = {
    "nearest": ("nearest", {}),
    "insertion": ("insertion", {}),
    "2opt": ("2opt", {}),
    "2opt-every-start": ("", {}),
    "ortools-1s": ("ortools", {"time_limit": 1.0}),
    "ortools-10s": ("ortools", {"time_limit": 10.0}),
    "r2-net": ("r2-net", {}),
    "r2": ("r2", {}),
    # not a default (chosen on nothing): what four times the default's start cities (128 trees) buys on these instances
    "r2-16-starts": ("r2", {"extra": {"tsp_starts": 16}}),
}
#: the arms run without --arms (r2-16-starts costs about four times r2: only on request)
DEFAULT_ARMS = [label for label in ARMS if label != "r2-16-starts"]


def every_start_2opt(coords: np.ndarray) -> np.ndarray:
    """2-opt from the nearest-neighbour tour of every start city, the shortest kept (the first on ties)."""
    n = len(coords)
    best: tuple[float, np.ndarray] | None = None
    for s in range(n):
        perm = start_permutation(n, s)
        d = distance_matrix(coords[perm])
        tour = rotate_to_start(perm[polish(nearest_neighbour_tour(d), d)])
        length = tour_length(coords, tour)
        if best is None or length < best[0]:
            best = (length, tour)
    assert best is not None and not check_tour(best[1], n)
    return best[1]


def run_control(path: Path, inst: TSPInstanceSet) -> list[TSPSolution]:
    if path.exists():
        _, sols = load_tsp_solutions(path)
        if [s.id for s in sols] == inst.ids:
            return sols
    sols = []
    for iid, c in zip(inst.ids, inst.coords):
        cpu, wall = time.process_time(), time.perf_counter()
        tour = every_start_2opt(c)
        s = TSPSolution(iid, tour, tour_length(c, tour), time.perf_counter() - wall)
        s.extra["cpu_seconds"] = time.process_time() - cpu
        sols.append(s)
    save_tsp_solutions(path, "2opt-every-start", sols, inst)
    return sols


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(REPO / "benchmarks" / "data" / "tsplib"), help="folder of .tsp files")
    p.add_argument(
        "--arms", nargs="*", default=DEFAULT_ARMS, choices=list(ARMS), help="methods to run (default: all but r2-16-starts)"
    )
    p.add_argument("--model", default=None, help="R2Zero TSP model (default: the shipped one nearest each size)")
    p.add_argument("--out-dir", default=str(REPO / "docs" / "results" / "tsp"))
    args = p.parse_args()
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lib = load_tsplib(args.data)
    by_name = lib.by_name()
    inst = lib.instance_set()
    rows = []
    for label in args.arms:
        method, extra = ARMS[label]
        path = out / f"tsplib_{label}.json"
        if method:
            sols = run_arm(path, inst, method, SolveOptions(model=args.model, **extra))
        else:
            sols = run_control(path, inst)
        rows.append((label, sols))
        print(f"{label}: done", flush=True)
    names = inst.ids
    gap = {(label, s.id): by_name[s.id].describe(s.tour)["gap"] for label, sols in rows for s in sols if by_name[s.id].optimum}
    lines = [
        f"TSPLIB, {len(names)} EUC_2D instances ({', '.join(names)}); gap: TSPLIB length / published optimum - 1 per "
        "instance; CPU: process CPU seconds per instance (shared machine).",
        "",
        "| method | mean gap to optimum | max gap | CPU s / instance | wall s / instance |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, sols in rows:
        g = np.array([gap[(label, s.id)] for s in sols if (label, s.id) in gap])
        cpu = np.array([s.extra.get("cpu_seconds", np.nan) for s in sols])
        secs = np.array([s.seconds for s in sols])
        lines.append(f"| {label} | {100 * g.mean():.2f}% | {100 * g.max():.2f}% | {np.nanmean(cpu):.3f} | {secs.mean():.3f} |")
    lines += ["", "| instance | n | optimum | " + " | ".join(label for label, _ in rows) + " |"]
    lines.append("|---|---:|---:|" + "---:|" * len(rows))
    for name in names:
        t = by_name[name]
        cells = [f"{100 * gap[(label, name)]:.2f}%" if (label, name) in gap else "" for label, _ in rows]
        lines.append(f"| {name} | {len(t.coords)} | {t.optimum} | " + " | ".join(cells) + " |")
    (out / "tsplib.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

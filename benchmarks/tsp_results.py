"""Every TSP method on generated instances: mean tour length, mean gap to OR-Tools with a generous time limit,
seconds per instance (issue 17). The figures of docs/tsp.md and the TSP section of docs/results.md.

Instances are drawn exactly as ``sb3-r2 generate --problem tsp --n-items N --count C --seed S`` draws them. Every
method solves one instance at a time in this process through :func:`sb3_r2.baselines.tsp.runner.solve_tsp_instance`
(the path of ``sb3-r2 solve --problem tsp``: every tour checked, its length recomputed). The reference is
``ortools`` with ``--ref-time-limit`` seconds of guided local search; the gap of a method is the mean over
instances of ``length / reference - 1`` (negative where a method beat the reference). Seconds are wall time per
instance, with process CPU seconds beside them (the machine may be shared).

The full measurement::

    python benchmarks/tsp_results.py --n 20 --ref-time-limit 5 --count-for mcts-200=20 r2-played-100=30 r2-played-300=10
    python benchmarks/tsp_results.py --n 50 --ref-time-limit 10 --count-for mcts-200=10 r2-played-100=10 \
        --arms nearest insertion 2opt ortools-1s mcts-200 r2-net r2-played-100 r2

Outputs in ``--out-dir`` (default ``docs/results/tsp``): one solutions file per method and size
(``tsp{N}_{label}.json``; a file already there for the same instances is read instead of solving again, so a
killed run resumes at the next method) and ``tsp{N}.md``, the table.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.tsp.runner import method_settings, solve_tsp_instance
from sb3_r2.envs.tsp import TSPInstanceSet, TSPSolution, generate_coords, load_tsp_solutions, save_tsp_solutions

REPO = Path(__file__).resolve().parents[1]
#: label -> (method, options beyond the defaults)
ARMS: dict[str, tuple[str, dict]] = {
    "nearest": ("nearest", {}),
    "insertion": ("insertion", {}),
    "2opt": ("2opt", {}),
    "ortools-1s": ("ortools", {"time_limit": 1.0}),
    "mcts-200": ("mcts", {"simulations": 200}),
    "r2-net": ("r2-net", {}),
    # the played path of one Gumbel tree (no roll-outs, variants or 2-opt): what r2 was before the multi-start search
    "r2-played-100": ("r2", {"simulations": 100, "incumbent": False}),
    "r2-played-300": ("r2", {"simulations": 300, "incumbent": False}),
    # the defaults of sb3-r2 solve --problem tsp --method r2 (sb3_r2.baselines.tsp.R2_TSP_*)
    "r2": ("r2", {}),
}


def instances(n: int, count: int, seed: int) -> TSPInstanceSet:
    """The instances of ``sb3-r2 generate --problem tsp --n-items n --count count --seed seed``."""
    rng = np.random.default_rng(seed)
    coords = [generate_coords(n, rng) for _ in range(count)]
    return TSPInstanceSet(coords, [f"tsp-{n}-s{seed}-{k}" for k in range(count)])


def run_arm(path: Path, inst: TSPInstanceSet, method: str, opts: SolveOptions) -> list[TSPSolution]:
    """The solutions of one arm, read from ``path`` when it holds these instances, else solved and written."""
    if path.exists():
        _, sols = load_tsp_solutions(path)
        if [s.id for s in sols] == inst.ids:
            return sols
    sols = []
    for iid, c in zip(inst.ids, inst.coords):
        cpu = time.process_time()
        s = solve_tsp_instance(method, opts, iid, c)
        s.extra["cpu_seconds"] = time.process_time() - cpu
        sols.append(s)
    save_tsp_solutions(path, method, sols, inst, settings=method_settings(method, opts))
    return sols


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=20, help="cities (default: 20)")
    p.add_argument("--count", type=int, default=100, help="instances (default: 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ref-time-limit", type=float, default=5.0, help="seconds of the OR-Tools reference (default: 5)")
    p.add_argument("--arms", nargs="*", default=list(ARMS), choices=list(ARMS), help="methods to run (default: all)")
    p.add_argument("--count-for", nargs="*", default=[], metavar="ARM=K", help="solve only the first K instances")
    p.add_argument("--model", default=None, help="R2Zero TSP model (default: the shipped one nearest --n)")
    p.add_argument("--out-dir", default=str(REPO / "docs" / "results" / "tsp"))
    args = p.parse_args()
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    limits = {k: int(v) for k, v in (a.split("=") for a in args.count_for)}
    inst = instances(args.n, args.count, args.seed)
    ref_label = f"ortools-{args.ref_time_limit:g}s"
    ref = run_arm(out / f"tsp{args.n}_{ref_label}.json", inst, "ortools", SolveOptions(time_limit=args.ref_time_limit))
    ref_len = {s.id: s.length for s in ref}
    rows = [(ref_label + " (reference)", ref)]
    for label in args.arms:
        method, extra = ARMS[label]
        k = limits.get(label, args.count)
        sub = TSPInstanceSet(inst.coords[:k], inst.ids[:k])
        opts = SolveOptions(model=args.model, **extra)
        sols = run_arm(out / f"tsp{args.n}_{label}.json", sub, method, opts)
        rows.append((label, sols))
        print(f"{label}: done", flush=True)
    lines = [
        f"TSP-{args.n}, {args.count} instances (seed {args.seed}); gap: mean of length / reference - 1 per instance, "
        f"the reference OR-Tools GLS at {args.ref_time_limit:g} s.",
        "",
        "| method | instances | mean length | mean gap to reference | reference mean length on those instances"
        " | s / instance (wall) | CPU s / instance |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    summary = {}
    for label, sols in rows:
        lengths = np.array([s.length for s in sols])
        gaps = np.array([s.length / ref_len[s.id] - 1 for s in sols])
        secs = np.array([s.seconds for s in sols])
        cpu = np.array([s.extra.get("cpu_seconds", np.nan) for s in sols])
        ref_sub = np.mean([ref_len[s.id] for s in sols])
        summary[label] = {"count": len(sols), "mean_length": lengths.mean(), "mean_gap": gaps.mean(), "seconds": secs.mean()}
        lines.append(
            f"| {label} | {len(sols)} | {lengths.mean():.4f} | {100 * gaps.mean():.2f}% | {ref_sub:.4f} "
            f"| {secs.mean():.3f} | {np.nanmean(cpu):.3f} |"
        )
    (out / f"tsp{args.n}.md").write_text("\n".join(lines) + "\n")
    (out / f"tsp{args.n}_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

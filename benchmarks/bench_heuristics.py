"""Classical baselines on generated instances: mean reward, share of optimal packings, seconds per instance.

Example (the README's numbers)::

    nice -n 10 .venv/bin/python benchmarks/bench_heuristics.py --dim 2 --n-items 10 20 30 50 --count 20 \\
        --methods lego rectpack ep --starts 16 --beam 16
    nice -n 10 .venv/bin/python benchmarks/bench_heuristics.py --dim 3 --n-items 10 20 30 50 --count 20 \\
        --methods lego ep --starts 16 --beam 16

Instances are drawn as ``sb3-r2 generate`` draws them (one generator seeded with ``--seed`` for the whole
set of each size), every packing is checked for feasibility, and each method first solves a tiny
instance so that compilation (numba) is not timed. Prints a markdown table.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.runner import solve_instances
from sb3_r2.envs.generator import generate
from sb3_r2.envs.instances import InstanceSet

TWO_D_ONLY = {"rectpack"}


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dim", type=int, choices=(2, 3), default=2)
    p.add_argument("--n-items", type=int, nargs="+", default=[10, 20, 30, 50])
    p.add_argument("--count", type=int, default=20, help="instances per size (default: 20)")
    p.add_argument("--seed", type=int, default=0, help="instance seed (default: 0)")
    p.add_argument("--side", type=int, default=10)
    p.add_argument("--methods", nargs="+", default=["lego", "rectpack", "ep"])
    p.add_argument("--starts", type=int, default=1, help="starts of ep (default: 1)")
    p.add_argument("--beam", type=int, default=1, help="beam width of ep (default: 1)")
    p.add_argument("--time-limit", type=float, default=None, help="seconds per instance (default: each method's)")
    p.add_argument("--workers", type=int, default=None, help="CP-SAT workers (ep-cpsat)")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    methods = [m for m in args.methods if not (args.dim == 3 and m in TWO_D_ONLY)]
    skipped = sorted(set(args.methods) - set(methods))
    opts = SolveOptions(time_limit=args.time_limit, workers=args.workers, starts=args.starts, beam=args.beam)
    warm = InstanceSet(args.dim, [generate(args.dim, 4, args.side, 0)])
    for m in methods:
        solve_instances(warm, m, opts)
    print(
        f"{args.dim}D, side {args.side}, {args.count} instances per size, seed {args.seed}, "
        f"starts {args.starts}, beam {args.beam}, time limit {args.time_limit}"
    )
    if skipped:
        print(f"(skipped for 3D: {', '.join(skipped)})")
    print()
    print("| items | method | reward (mean ± std) | optimal | seconds (mean / max) |")
    print("|---:|---|---|---:|---|")
    for n in args.n_items:
        rng = np.random.default_rng(args.seed)
        inst = InstanceSet(args.dim, [generate(args.dim, n, args.side, rng) for _ in range(args.count)])
        for m in methods:
            sols = solve_instances(inst, m, opts)
            r = np.array([s.reward for s in sols])
            t = np.array([s.seconds for s in sols])
            opt = np.mean(r >= 1 - 1e-9)
            print(f"| {n} | {m} | {r.mean():.4f} ± {r.std():.4f} | {opt:.0%} | {t.mean():.3f} / {t.max():.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How R2Zero networks generalise across instance sizes: every model against every size, network alone.

Each model (the shipped 10-item one and the per-size models ``sb3-r2 benchmark`` trained under
``DIR/models/``) plays ``r2-net`` (masked argmax, no search) on the benchmark's test set of every size, so
the table shows whether a network trained on ``n`` items packs ``m`` items well. With ``--simulations S``
it also runs ``r2`` (network + MCTS) for the diagonal and the shipped-model row.

Example (the table in docs/results.md)::

    python benchmarks/cross_size.py --out /work/runs/bench-b --dim 3 --sizes 10 20 30 50 --count 100

Test sets are those of ``sb3-r2 benchmark --out DIR`` (generated on first use with the same seeds, so
the first ``k`` instances of a 100-instance set are the ``k``-instance set).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.runner import solve_instances
from sb3_r2.experiments.benchmark import SHIPPED_SIZE, test_set
from sb3_r2.r2zero.inference import default_model_path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="a benchmark output folder (its models/ and instances/)")
    p.add_argument("--dim", type=int, choices=(2, 3), default=3)
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 30, 50])
    p.add_argument("--count", type=int, default=100, help="test instances per size (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="the benchmark's --seed (default: 0)")
    p.add_argument("--simulations", type=int, default=0, help="also run r2 with this many simulations (0: no)")
    args = p.parse_args()

    models: dict[str, str] = {f"{SHIPPED_SIZE} (shipped)": str(default_model_path(args.dim))}
    for n in args.sizes:
        path = os.path.join(args.out, "models", f"{args.dim}d_{n}.zip")
        if n != SHIPPED_SIZE and os.path.exists(path):
            models[str(n)] = path
    header = "| model trained on | " + " | ".join(f"{n} items" for n in args.sizes) + " |"
    print(f"r2-net, {args.dim}D, mean reward (± std) over {args.count} instances; seconds per instance in brackets\n")
    print(header)
    print("|---" * (len(args.sizes) + 1) + "|")
    for name, path in models.items():
        cells = []
        for n in args.sizes:
            inst = test_set(args.out, args.dim, n, args.count, args.seed)
            t0 = time.perf_counter()
            sols = solve_instances(inst, "r2-net", SolveOptions(model=path))
            r = np.array([s.reward for s in sols])
            cells.append(f"{r.mean():.3f} (± {r.std():.3f}) [{(time.perf_counter() - t0) / len(sols):.2f}]")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    if args.simulations:
        print(f"\nr2 with {args.simulations} simulations: shipped model against the size's own model\n")
        for n in args.sizes:
            inst = test_set(args.out, args.dim, n, args.count, args.seed)
            shipped = f"{SHIPPED_SIZE} (shipped)"
            pairs = [(shipped, models[shipped])] + ([(str(n), models[str(n)])] if str(n) in models else [])
            for name, path in pairs:
                sols = solve_instances(inst, "r2", SolveOptions(model=path, simulations=args.simulations, rollout_mix=0.0))
                r = np.array([s.reward for s in sols])
                print(f"{args.dim}D-{n}, model {name}: {r.mean():.3f} (± {r.std():.3f}), optimal {np.mean(r >= 1 - 1e-9):.0%}")


if __name__ == "__main__":
    main()

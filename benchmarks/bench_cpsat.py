"""Benchmark the CP-SAT baseline (``sb3-r2 solve --method cpsat``) on generated instances.

Example (the figures in the CP-SAT section of the docs)::

    nice -n 10 python benchmarks/bench_cpsat.py --dim 2 --n-items 10 20 30 --count 5 --time-limit 30 --workers 2

Instances come from the generator exactly as ``sb3-r2 generate --seed S`` draws them (one generator
seeded with ``--seed``, instances drawn in turn), so every one has a perfect packing (reward 1.0).
A packing CP-SAT did not find (``extra["feasible"]`` False, the Lego fallback) scores 0, as in the paper.
Every packing is checked with :func:`sb3_r2.envs.geometry.check_packing`.

Besides wall-clock seconds the table shows process CPU seconds (all CP-SAT threads): on a shared
machine wall time depends on the load, CPU time much less so.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import numpy as np

from sb3_r2.baselines.cpsat import solve_cpsat
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import check_packing, packing_reward


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run(dim: int, n_items: int, count: int, time_limit: float, workers: int, seed: int, support: bool, side: int) -> dict:
    """Solve ``count`` instances of one size; one line per instance on stdout.

    :return: ``{"n_items", "reward", "optimal", "seconds", "cpu"}``: means over the instances.
    """
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(count):
        items = generate(dim, n_items, side, rng)
        t0, c0 = time.perf_counter(), _cpu()
        res = solve_cpsat(items, dim, time_limit=time_limit, workers=workers, support=support, seed=seed)
        seconds, cpu = time.perf_counter() - t0, _cpu() - c0
        errors = check_packing(items, res.positions, res.sizes, support=support)
        if errors:
            raise RuntimeError(f"infeasible packing for instance {k}: {errors[0]}")
        feasible = bool(res.extra.get("feasible", True))
        reward = packing_reward(items, res.positions, res.sizes) if feasible else 0.0
        rows.append((reward, bool(res.extra["optimal"]), seconds, cpu))
        print(
            f"  {dim}D n={n_items} #{k}: reward {reward:.4f} {res.extra['status']:<10} {seconds:6.2f} s  cpu {cpu:6.2f} s"
            f"  ({res.extra.get('phase', '?')})",
            flush=True,
        )
    mean = np.array(rows, dtype=np.float64).mean(axis=0)
    return {"n_items": n_items, "reward": mean[0], "optimal": mean[1], "seconds": mean[2], "cpu": mean[3]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dim", type=int, choices=(2, 3), required=True)
    p.add_argument("--n-items", type=int, nargs="+", required=True, help="one or more instance sizes")
    p.add_argument("--count", type=int, default=5, help="instances per size (default: 5)")
    p.add_argument("--time-limit", type=float, default=30.0, help="seconds per instance (default: 30)")
    p.add_argument("--workers", type=int, default=2, help="CP-SAT workers (default: 2)")
    p.add_argument("--seed", type=int, default=0, help="instance and CP-SAT seed (default: 0)")
    p.add_argument("--side", type=int, default=10, help="side of the square/cube cut into items (default: 10)")
    p.add_argument("--no-support", dest="support", action="store_false", help="drop the centre-of-gravity constraint")
    args = p.parse_args(argv)
    # compile the Lego heuristic (numba), which supplies the bounds, before anything is timed
    solve_cpsat(generate(args.dim, 3, 3, 0), args.dim, time_limit=5.0, workers=1, support=args.support)
    results = [
        run(args.dim, n, args.count, args.time_limit, args.workers, args.seed, args.support, args.side) for n in args.n_items
    ]
    print(
        f"\nCP-SAT, {args.dim}D, support={args.support}, {args.workers} workers, time limit {args.time_limit:g} s, "
        f"{args.count} instances per size (seed {args.seed})"
    )
    print(f"{'items':>5}  {'mean reward':>11}  {'optimal':>7}  {'mean s':>7}  {'mean cpu s':>10}")
    for r in results:
        print(f"{r['n_items']:>5}  {r['reward']:>11.4f}  {r['optimal']:>7.0%}  {r['seconds']:>7.2f}  {r['cpu']:>10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

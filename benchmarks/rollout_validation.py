"""``--method r2`` with each roll-out policy (``--rollout``) on a side-30 *validation* set, against rectpack in 2D: the
measurement that chooses :data:`sb3_r2.baselines.R2_DEFAULT_ROLLOUT` (docs/search_levers.md, "Roll-out policies").

The instances are :func:`sb3_r2.experiments.benchmark.test_set`'s at ``--seed`` (default 1; ``benchmarks/side30.py``'s
test sets are seed 0), ``--count`` per cell. Every arm is ``sb3-r2 solve --method r2`` with its defaults (roll-outs mixed
at ``lambda = 0.5``, 128 simulations in 2D, 64 in 3D, the incumbent, the shipped model) and ``--rollout NAME``; the
arm ``rectpack`` is the rectpack portfolio with its default 2 s (2D only). Rewards do not depend on the machine's load
(every r2 arm is deterministic; rectpack's 2 s are wall time, so a loaded machine may cut its tries); times are process
CPU seconds per instance, measured around each arm's run (``-`` where a run resumed a partial file).

Each (cell, arm) is one resumable solutions file ``OUT/solutions/{d}d_{n}_{arm}.json``; the report ``OUT/rollouts.md``
has per cell: mean reward, optimal %, CPU seconds per instance, and wins / ties / losses against the ``ep`` arm and
against rectpack. Example (the table of docs/search_levers.md)::

    python benchmarks/rollout_validation.py --out runs/rollouts --count 20 --cells 2d-30 2d-50 3d-30
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence

import numpy as np

from sb3_r2.baselines import ROLLOUTS, ROLLOUTS_2D, SolveOptions, score
from sb3_r2.baselines.runner import solve_to_file
from sb3_r2.common.files import atomic_path, write_json_atomic
from sb3_r2.envs.instances import load_solutions
from sb3_r2.experiments.benchmark import test_set

SIDE = 30
ARMS = (*ROLLOUTS, "rectpack")


def _cell(name: str) -> tuple[int, int]:
    d, n = name.lower().split("-")
    if d not in ("2d", "3d") or not n.isdigit():
        raise argparse.ArgumentTypeError(f"a cell is like 2d-30, got {name!r}")
    return int(d[0]), int(n)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="results folder (instances/, solutions/, cpu/, rollouts.md)")
    p.add_argument("--count", type=int, default=20, help="instances per cell (default: 20)")
    p.add_argument("--cells", type=_cell, nargs="+", default=[(2, 30), (2, 50), (3, 30)], help="e.g. 2d-30 3d-30")
    p.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS), help="roll-outs (and rectpack) to run")
    p.add_argument("--seed", type=int, default=1, help="the validation set's seed (default: 1; the test sets' is 0)")
    p.add_argument(
        "--rectpack-time-limit",
        type=float,
        default=None,
        help="rectpack's wall seconds per instance (default: its 2 s); on a loaded machine 2 s of wall time leave it a "
        "fraction of its CPU time (its arm is then rectpack-{T}s)",
    )
    p.add_argument(
        "--polish-iters",
        type=int,
        default=0,
        help="the r2 arms polish their answers by this many rounds of ruin and recreate (--polish-iters; default: 0, "
        "off); the arm is then NAME+polishN",
    )
    p.add_argument(
        "--simulations",
        type=int,
        default=None,
        help="the r2 arms' simulations per move (default: r2's own, 64 in 3D, 128 in 2D); the arm is then NAME@S",
    )
    return p.parse_args(argv)


def run(args: argparse.Namespace) -> dict[tuple[int, int], dict[str, dict]]:
    """Solve every (cell, arm) not yet finished; per cell and arm the rewards and the CPU seconds per instance."""
    out: dict[tuple[int, int], dict[str, dict]] = {}
    os.makedirs(os.path.join(args.out, "cpu"), exist_ok=True)
    for dim, n in args.cells:
        inst = test_set(args.out, dim, n, args.count, args.seed, SIDE)
        out[(dim, n)] = {}
        for arm in args.arms:
            if (dim == 3 and arm in ROLLOUTS_2D) or (dim == 3 and arm == "rectpack"):
                continue
            label = arm
            if arm == "rectpack" and args.rectpack_time_limit is not None:
                label = f"rectpack-{args.rectpack_time_limit:g}s"
            if arm != "rectpack":
                label += (f"+polish{args.polish_iters}" if args.polish_iters else "") + (
                    f"@{args.simulations}" if args.simulations is not None else ""
                )
            path = os.path.join(args.out, "solutions", f"{dim}d_{n}_{label}.json")
            cpu_path = os.path.join(args.out, "cpu", f"{dim}d_{n}_{label}.json")
            if not os.path.exists(path):
                if arm == "rectpack":
                    method, opts = "rectpack", SolveOptions(time_limit=args.rectpack_time_limit)
                else:
                    method = "r2"
                    opts = SolveOptions(rollout=arm, polish_iters=args.polish_iters or None, simulations=args.simulations)
                t0 = time.process_time()
                _, kept = solve_to_file(path, inst, method, opts)
                cpu = (time.process_time() - t0) / len(inst) if kept == 0 else None
                write_json_atomic(cpu_path, {"cpu_s_per_instance": cpu})
                print(f"{dim}D-{n} {label}: {cpu} CPU s per instance", flush=True)
            cpu = json.loads(open(cpu_path).read())["cpu_s_per_instance"] if os.path.exists(cpu_path) else None
            rewards = np.array([score(s) for s in load_solutions(path)[2]])
            out[(dim, n)][label] = {"rewards": rewards, "cpu": cpu}
    return out


def _wtl(a: np.ndarray, b: np.ndarray) -> str:
    eps = 1e-9
    return f"{int(np.sum(a > b + eps))}/{int(np.sum(np.abs(a - b) <= eps))}/{int(np.sum(a < b - eps))}"


def report(results: dict[tuple[int, int], dict[str, dict]], count: int, seed: int) -> str:
    lines = [
        f"r2 by roll-out, side {SIDE}, validation set (seed {seed}), {count} instances per cell; times: process CPU "
        "seconds per instance",
        "",
        "| cell | arm | mean reward | optimal % | CPU s / instance | vs ep (W/T/L) | vs rectpack (W/T/L) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (dim, n), arms in results.items():
        ep = arms.get("ep")
        rp = next((r for a, r in arms.items() if a.startswith("rectpack")), None)
        for arm, r in arms.items():
            rew, cpu = r["rewards"], r["cpu"]
            opt = 100.0 * float(np.mean(rew >= 1.0 - 1e-12))
            lines.append(
                f"| {dim}D-{n} | {arm} | {rew.mean():.4f} | {opt:.0f}% | {'-' if cpu is None else f'{cpu:.2f}'} | "
                f"{_wtl(rew, ep['rewards']) if ep is not None and arm != 'ep' else ''} | "
                f"{_wtl(rew, rp['rewards']) if rp is not None and not arm.startswith('rectpack') else ''} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    text = report(run(args), args.count, args.seed)
    with atomic_path(os.path.join(args.out, "rollouts.md")) as tmp:
        tmp.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()

"""Train R2Zero briefly and compare it with every other method on a small 10-item instance set.

``sb3-r2 demo`` (the README's first command) generates a test set (default: 20 instances of 2D with 10
items), trains R2Zero from scratch for a small budget, and solves the set with random play, Lego, the
extreme-point heuristic, the rectpack portfolio (2D), plain MCTS, the freshly trained network (alone
and with MCTS), the shipped pretrained model, and CP-SAT. It prints a markdown table of mean reward,
optimality and seconds per instance and writes it, the model and every solutions file under ``--out``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time
from dataclasses import replace

import numpy as np

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dim", type=int, choices=(2, 3), default=2, help="2 or 3 (default: 2)")
    p.add_argument("--n-items", type=int, default=10, help="items per instance (default: 10)")
    p.add_argument("--count", type=int, default=20, help="test instances (default: 20)")
    p.add_argument("--timesteps", type=int, default=3000, help="moves of R2Zero self-play training (default: 3000)")
    p.add_argument("--simulations", type=int, default=64, help="MCTS simulations per move, training and solving (default: 64)")
    p.add_argument("--time-limit", type=float, default=2.0, help="seconds per instance for CP-SAT (default: 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="demo-results", help="output folder (default: demo-results)")


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import torch as th

    from sb3_r2.baselines import R2_DEFAULT_ROLLOUT, SolveOptions, score
    from sb3_r2.baselines.runner import solve_instances
    from sb3_r2.common.files import atomic_path
    from sb3_r2.envs import InstanceSet, generate, save_instances, save_solutions
    from sb3_r2.r2zero import R2Zero
    from sb3_r2.r2zero.inference import default_model_path

    th.set_num_threads(1)  # small batches: one thread is fastest on a small, shared CPU
    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng(10_000 + args.seed)
    inst = InstanceSet(args.dim, [generate(args.dim, args.n_items, 10, rng) for _ in range(args.count)])
    save_instances(os.path.join(args.out, "instances.json"), inst)

    env = gym.make(f"BinPack{args.dim}D-v0", n_items=args.n_items)
    print(f"training R2Zero on {args.dim}D-{args.n_items} for {args.timesteps} moves, {args.simulations} simulations per move")
    t0 = time.perf_counter()
    model = R2Zero(
        "SetPolicy",
        env,
        n_simulations=args.simulations,
        episodes_per_iteration=25,
        n_parallel_games=25,
        seed=args.seed,
        device="cpu",
    )
    model.learn(total_timesteps=args.timesteps)
    train_s = time.perf_counter() - t0
    model_path = os.path.join(args.out, "r2zero.zip")
    model.save(model_path)
    print(f"trained in {train_s:.0f} s, saved {model_path}")

    opts = SolveOptions(seed=args.seed, simulations=args.simulations, time_limit=args.time_limit, starts=16, beam=16)
    runs: list[tuple[str, str, SolveOptions]] = [
        ("random", "random", opts),
        ("lego", "lego", opts),
        ("ep (16 starts, beam 16)", "ep", opts),
    ]
    if args.dim == 2 and importlib.util.find_spec("rectpack"):
        runs.append(("rectpack portfolio", "rectpack", opts))
    rollouts = f"{args.simulations} sims, {R2_DEFAULT_ROLLOUT[args.dim]} roll-outs"
    runs += [
        (f"plain MCTS ({args.simulations} sims)", "mcts", opts),
        ("r2-net (this run)", "r2-net", replace(opts, model=model_path)),
        (f"r2 (this run, {rollouts})", "r2", replace(opts, model=model_path)),
    ]
    try:
        default_model_path(args.dim)
        if args.n_items == 10:
            runs.append((f"r2 (shipped model, {rollouts})", "r2", opts))
    except FileNotFoundError:
        pass
    if importlib.util.find_spec("ortools"):
        runs.append((f"cpsat ({args.time_limit:g} s)", "cpsat", opts))

    header = (
        f"{args.count} instances of {args.dim}D with {args.n_items} items (seed {args.seed}); "
        f"R2Zero trained {train_s:.0f} s for {args.timesteps} moves\n"
    )
    lines = ["| method | mean reward (± std) | optimal % | seconds / instance |", "|---|---|---|---|"]
    # the table once, in order: its header now, then each row as soon as its method is done
    print("\n" + header + "\n" + "\n".join(lines), flush=True)
    for label, method, o in runs:
        sols = solve_instances(inst, method, o)
        save_solutions(os.path.join(args.out, f"solutions_{method}_{len(lines)}.json"), args.dim, method, sols)
        r = np.array([score(s) for s in sols])
        sec = np.mean([s.seconds for s in sols])
        lines.append(f"| {label} | {r.mean():.3f} (± {r.std():.3f}) | {100 * np.mean(r >= 1 - 1e-9):.0f} | {sec:.3f} |")
        print(lines[-1], flush=True)
    results = os.path.join(args.out, "results.md")
    with atomic_path(results) as tmp:
        tmp.write_text(header + "\n" + "\n".join(lines) + "\n")
    print(f"\nwrote {results}")
    return 0

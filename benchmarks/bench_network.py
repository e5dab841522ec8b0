"""Per-call time of ``SetPolicy.evaluate_numpy`` (the MCTS leaf evaluator): torch forward against the numpy forward.

R2Zero's default SetPolicy (untrained), on states of random 10-item games of the real env, at the batch sizes
tree search uses. ``K`` is the batch's trimmed candidate count (the network only sees slots up to the last
valid one). Both paths are timed alternately in the same process (best of several rounds, so that other
jobs on the machine affect both alike) and checked equal (``max |dp|``, ``max |dv|``). The numpy column is
what ``evaluate_numpy`` runs, torch above ``SetPolicy.numpy_forward_max_rows``.

    python benchmarks/bench_network.py                    # 2D and 3D, B = 1 8 32 50, 1 torch thread
    python benchmarks/bench_network.py --dims 3 --batch 1 100 --threads 2
    python benchmarks/bench_network.py --search 1,300 32,300 50,50   # also bench_mcts's search, both paths

With ``--search B,SIMS ...`` it also runs ``benchmarks/bench_mcts.py``'s full games with ``B`` trees and ``SIMS``
simulations per move, once with the torch forward (``SetPolicy.numpy_forward_max_rows = 0``) and once with
the numpy forward, alternating for two rounds, and prints the best simulations/s of each.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch as th

import sb3_r2  # noqa: F401  (registers the envs)
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.policies import SetPolicy


def game_states(dim: int, n_items: int, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` observations of random legal games: ``(actions (n, K, F), masks (n, K))``."""
    env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=n_items)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    while len(out) < n:
        out.append(obs)
        obs, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
        if term or trunc:
            obs, _ = env.reset(seed=seed + len(out))
    return np.stack([o["actions"] for o in out]), np.stack([o["action_mask"] for o in out])


def best_time(fn: Callable[[], object], calls: int, rounds: int) -> float:
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    p.add_argument("--batch", type=int, nargs="+", default=[1, 8, 32, 50])
    p.add_argument("--n-items", type=int, default=10)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--budget", type=float, default=0.2, help="seconds per timing round and path (about)")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--search", nargs="*", default=[], metavar="B,SIMS", help="bench_mcts cells to time with both paths")
    args = p.parse_args()
    th.set_num_threads(args.threads)
    print(f"torch threads {th.get_num_threads()}, {args.n_items} items, default SetPolicy, per-call time in microseconds")
    print(f"{'dim':>3} {'B':>4} {'K':>4} {'torch us':>9} {'numpy us':>9} {'speed-up':>8} {'max |dp|':>9} {'max |dv|':>9}")
    for dim in args.dims:
        env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=args.n_items)
        policy = R2Zero("SetPolicy", env, seed=args.seed, device="cpu").policy
        states_a, states_m = game_states(dim, args.n_items, max(args.batch), args.seed)
        for b in args.batch:
            a, m = states_a[:b], states_m[:b]
            k = int(np.flatnonzero(m.any(axis=0))[-1]) + 1
            p_torch, v_torch = policy._evaluate_torch(a, m)
            p_np, v_np = policy.evaluate_numpy(a, m)
            once = best_time(lambda: policy._evaluate_torch(a, m), 3, 1)  # noqa: B023
            calls = max(3, int(args.budget / max(once, 1e-6)))
            t_torch = t_np = float("inf")
            for _ in range(args.rounds):  # alternate, so that a busy spell hits both paths
                t_torch = min(t_torch, best_time(lambda: policy._evaluate_torch(a, m), calls, 1))  # noqa: B023
                t_np = min(t_np, best_time(lambda: policy.evaluate_numpy(a, m), calls, 1))  # noqa: B023
            dp, dv = float(np.abs(p_np - p_torch).max()), float(np.abs(v_np - v_torch).max())
            # above the crossover evaluate_numpy itself runs torch
            note = "" if m.size <= policy.numpy_forward_max_rows else "  (above numpy_forward_max_rows: torch)"
            times = f"{t_torch * 1e6:>9.0f} {t_np * 1e6:>9.0f} {t_torch / t_np:>7.2f}x"
            print(f"{dim:>3} {b:>4} {k:>4} {times} {dp:>9.1e} {dv:>9.1e}{note}")
    if args.search:
        search_table(args.dims, [tuple(int(v) for v in cell.split(",")) for cell in args.search], args.n_items, args.seed)


def search_table(dims: list[int], cells: list[tuple[int, int]], n_items: int, seed: int) -> None:
    """bench_mcts's simulations/s with the torch forward against the numpy forward (best of two alternating rounds)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_mcts import bench

    default = SetPolicy.numpy_forward_max_rows
    print("\nsearch (bench_mcts, full games): simulations/s, best of 2; torch forward against numpy forward")
    print(f"{'dim':>3} {'B':>4} {'sims':>5} {'torch':>7} {'numpy':>7} {'speed-up':>8} {'net share':>9} {'env share':>9}")
    try:
        for dim in dims:
            for b, sims in cells:
                best: dict[str, dict[str, float]] = {}
                for _ in range(2):
                    for name, rows in (("torch", 0), ("numpy", default)):
                        SetPolicy.numpy_forward_max_rows = rows
                        r = bench(dim, b, sims, n_items, None, seed)
                        if name not in best or r["sims_per_s"] > best[name]["sims_per_s"]:
                            best[name] = r
                t, n = best["torch"], best["numpy"]
                shares = f"{n['eval_share']:>9.0%} {n['env_share']:>9.0%}"
                rates = f"{t['sims_per_s']:>7.0f} {n['sims_per_s']:>7.0f} {n['sims_per_s'] / t['sims_per_s']:>7.2f}x"
                print(f"{dim:>3} {b:>4} {sims:>5} {rates} {shares}")
    finally:
        SetPolicy.numpy_forward_max_rows = default


if __name__ == "__main__":
    main()

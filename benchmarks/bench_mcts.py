"""Speed of the batched MCTS (sb3_r2/common/mcts.py) with the SetPolicy network.

Reports per configuration: simulations per second (one simulation = one leaf of one tree) and the share
of search wall time spent in network evaluation (the leaf evaluator call), with ``B`` games searched in
lockstep. Untrained network, fresh 10-item instances, one full game per tree (tree reuse on).

    python benchmarks/bench_mcts.py                      # 2D and 3D, B = 1 8 32 50, 50 simulations
    python benchmarks/bench_mcts.py --dims 2 --parallel 32 --simulations 20 --moves 3   # short
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import torch as th

import sb3_r2  # noqa: F401  (registers the envs)
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.r2zero import run_search_games


def bench(dim: int, n_parallel: int, n_simulations: int, n_items: int, moves: int | None, seed: int) -> dict[str, float]:
    env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=n_items)
    model = R2Zero("SetPolicy", env, n_simulations=n_simulations, seed=seed, device="cpu")
    sim = env.unwrapped
    states = []
    for k in range(n_parallel):
        sim.reset(seed=seed + k)
        states.append(sim.get_state())
    search = model._make_search(sim, n_parallel)
    t0 = time.perf_counter()
    if moves is None:
        run_search_games(model, sim, states, n_simulations, search=search)
    else:
        search.set_roots(list(range(n_parallel)), states)
        for _ in range(moves):
            search.search(list(range(n_parallel)), n_simulations)
    wall = time.perf_counter() - t0
    st = search.stats
    return {
        "sims_per_s": st["simulations"] / st["search_s"],
        "eval_share": st["evaluate_s"] / wall,
        "env_share": st["env_s"] / wall,
        "wall_s": wall,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    p.add_argument("--parallel", type=int, nargs="+", default=[1, 8, 32, 50])
    p.add_argument("--simulations", type=int, default=50)
    p.add_argument("--n-items", type=int, default=10)
    p.add_argument("--moves", type=int, default=None, help="search this many moves at the root only (default: full games)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    if args.threads:
        th.set_num_threads(args.threads)
    print(f"torch threads {th.get_num_threads()}, {args.simulations} simulations/move, {args.n_items} items")
    print(f"{'dim':>3} {'B':>4} {'sims/s':>9} {'net share':>9} {'env share':>9} {'wall s':>7}")
    for dim in args.dims:
        for b in args.parallel:
            r = bench(dim, b, args.simulations, args.n_items, args.moves, args.seed)
            shares = f"{r['eval_share']:>9.0%} {r['env_share']:>9.0%}"
            print(f"{dim:>3} {b:>4} {r['sims_per_s']:>9.0f} {shares} {r['wall_s']:>7.1f}")


if __name__ == "__main__":
    main()

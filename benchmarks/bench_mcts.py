"""Speed of the batched tree search (sb3_r2/search/mcts.py), PUCT and Gumbel AlphaZero, with the SetPolicy network.

Reports per configuration: simulations per second (one simulation = one leaf of one tree) and the share
of search wall time spent in network evaluation (the leaf evaluator call) and in the env, with ``B`` games
searched in lockstep. Untrained network, fresh 10-item instances, one full game per tree (tree reuse on,
each move the search's ``selected_action``: PUCT's most visited, Gumbel's sequential-halving winner).

    python benchmarks/bench_mcts.py                      # 2D and 3D, B = 1 32 50, 50 simulations, both searches
    python benchmarks/bench_mcts.py --search gumbel --parallel 1 --simulations 32 --threads 1
    python benchmarks/bench_mcts.py --dims 2 --parallel 32 --simulations 20 --moves 3   # short
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import torch as th

import sb3_r2  # noqa: F401  (registers the envs)
from sb3_r2.r2zero import R2Zero
from sb3_r2.search.game_driver import play_games, selected_action
from sb3_r2.search.mcts import SEARCH_KINDS, make_search


def bench(
    dim: int, n_parallel: int, n_simulations: int, n_items: int, moves: int | None, seed: int, kind: str, max_considered: int
) -> dict[str, float]:
    env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=n_items)
    model = R2Zero("SetPolicy", env, n_simulations=n_simulations, seed=seed, device="cpu")
    sim = env.unwrapped
    states = []
    for k in range(n_parallel):
        sim.reset(seed=seed + k)
        states.append(sim.get_state())
    def make(n_trees: int):
        return make_search(
            sim,
            model._network_evaluator(),
            model._terminal_value,
            kind=kind,
            n_trees=n_trees,
            n_actions=sim.action_space.n,
            c_puct=model.c_puct,
            dirichlet_alpha=model.dirichlet_alpha,
            dirichlet_fraction=model.dirichlet_fraction,
            max_considered_actions=max_considered,
            rng=model._rng,
        )

    warm = make(1)  # untimed: numba's compilation and the first network calls
    warm.set_roots([0], states[:1])
    warm.search([0], 4)
    search = make(n_parallel)
    t0 = time.perf_counter()
    if moves is None:
        play_games(search, sim, states, n_simulations=n_simulations, choose=selected_action)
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
    p.add_argument("--parallel", type=int, nargs="+", default=[1, 32, 50])
    p.add_argument("--simulations", type=int, default=50)
    p.add_argument("--search", nargs="+", choices=SEARCH_KINDS, default=list(SEARCH_KINDS))
    p.add_argument("--max-considered-actions", type=int, default=16, help="Gumbel: actions considered at the root")
    p.add_argument("--n-items", type=int, default=10)
    p.add_argument("--moves", type=int, default=None, help="search this many moves at the root only (default: full games)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    if args.threads:
        th.set_num_threads(args.threads)
    print(f"torch threads {th.get_num_threads()}, {args.simulations} simulations/move, {args.n_items} items")
    print(f"{'search':>6} {'dim':>3} {'B':>4} {'sims/s':>9} {'net share':>9} {'env share':>9} {'wall s':>7}")
    for kind in args.search:
        for dim in args.dims:
            for b in args.parallel:
                r = bench(dim, b, args.simulations, args.n_items, args.moves, args.seed, kind, args.max_considered_actions)
                shares = f"{r['eval_share']:>9.0%} {r['env_share']:>9.0%}"
                print(f"{kind:>6} {dim:>3} {b:>4} {r['sims_per_s']:>9.0f} {shares} {r['wall_s']:>7.1f}", flush=True)


if __name__ == "__main__":
    main()

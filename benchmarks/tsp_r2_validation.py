"""Choose the defaults of ``sb3-r2 solve --problem tsp --method r2`` on a validation set (docs/tsp.md).

The validation instances are drawn as ``sb3-r2 generate --problem tsp --n-items N --count C --seed S`` with a seed
of their own (default 1; the benchmark's test set is seed 0). Every setting of the grid searches every instance
with :func:`sb3_r2.baselines.tsp.multi_start.search_tour` (the shipped model nearest ``N``); the table gives the
mean gap to the ``2opt`` method's tour (negative: shorter) and the process CPU seconds per instance (the machine
may be shared: CPU time, not wall time). Each tour is checked and its length recomputed.

    python benchmarks/tsp_r2_validation.py --n 20 --count 20
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from sb3_r2.baselines.tsp import rotate_to_start
from sb3_r2.baselines.tsp.heuristics import two_opt
from sb3_r2.baselines.tsp.local_search import polish
from sb3_r2.baselines.tsp.multi_start import search_tour, start_permutation
from sb3_r2.common.random_state import torch_threads
from sb3_r2.envs.tsp import check_tour, distance_matrix, generate_coords, tour_length
from sb3_r2.envs.tsp.env import nearest_neighbour_tour
from sb3_r2.r2zero.inference import load_model


def _start_tour(coords: np.ndarray, start: int) -> np.ndarray:
    """2-opt from the nearest-neighbour tour from ``start``, in the instance's labels from city 0."""
    perm = start_permutation(len(coords), start)
    d = distance_matrix(coords[perm])
    return rotate_to_start(perm[polish(nearest_neighbour_tour(d), d)])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--seed", type=int, default=1, help="validation seed (default: 1; the test set is seed 0)")
    p.add_argument("--simulations", type=int, nargs="+", default=[8, 16, 32])
    p.add_argument("--starts", type=int, nargs="+", default=[1, 4])
    p.add_argument("--transforms", type=int, nargs="+", default=[8])
    p.add_argument("--mix", type=float, nargs="+", default=[0.5, 1.0])
    p.add_argument("--search", nargs="+", default=["gumbel"])
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    coords = [generate_coords(args.n, rng) for _ in range(args.count)]
    ref = []
    for c in coords:
        d = distance_matrix(c)
        ref.append(tour_length(c, two_opt(nearest_neighbour_tour(d), d)))
    # the control: 2-opt from the nearest-neighbour tour of every start city, the best kept
    multi, cpu = [], 0.0
    for c, r in zip(coords, ref):
        t0 = time.process_time()
        best = min(tour_length(c, _start_tour(c, s)) for s in range(len(c)))
        cpu += time.process_time() - t0
        multi.append(best / r - 1)
    print(
        f"control, 2-opt from nearest neighbour of every start city: {100 * np.mean(multi):.2f}% "
        f"to 2opt, {cpu / len(coords):.4f} CPU s / instance"
    )
    model = load_model(None, problem="tsp", n_cities=args.n)
    print(f"TSP-{args.n}, {args.count} validation instances (seed {args.seed}); gap to 2opt; CPU s per instance")
    print("| search | simulations | starts | transforms | mix | mean gap to 2opt | CPU s / instance |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    grid = itertools.product(args.search, args.simulations, args.starts, args.transforms, args.mix)
    for search, sims, starts, transforms, mix in grid:
        gaps, cpu = [], 0.0
        with torch_threads(1):
            for c, r in zip(coords, ref):
                t0 = time.process_time()
                res = search_tour(
                    model, c, n_simulations=sims, n_starts=starts, n_transforms=transforms, rollout_mix=mix, search=search
                )
                cpu += time.process_time() - t0
                assert not check_tour(res.tour, len(c))
                gaps.append(tour_length(c, res.tour) / r - 1)
        print(
            f"| {search} | {sims} | {starts} | {transforms} | {mix:g} | {100 * np.mean(gaps):.2f}% "
            f"| {cpu / len(coords):.3f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()

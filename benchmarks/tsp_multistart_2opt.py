"""A control for the R2 search's multi-start answer (docs/tsp.md): 2-opt from the nearest-neighbour tour of every
start city (or the first ``--starts``), the best kept, on the instances of ``benchmarks/tsp_results.py``; the gap
to its OR-Tools reference file and the process CPU seconds per instance (the machine may be shared).

    python benchmarks/tsp_multistart_2opt.py --n 20 --ref docs/results/tsp/tsp20_ortools-5s.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tsp_results import instances  # noqa: E402

from sb3_r2.baselines.tsp import rotate_to_start  # noqa: E402
from sb3_r2.baselines.tsp.local_search import polish  # noqa: E402
from sb3_r2.baselines.tsp.multi_start import start_permutation  # noqa: E402
from sb3_r2.envs.tsp import check_tour, distance_matrix, load_tsp_solutions, tour_length  # noqa: E402
from sb3_r2.envs.tsp.env import nearest_neighbour_tour  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--count", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--starts", type=int, default=None, help="start cities (default: all)")
    p.add_argument("--ref", required=True, help="the OR-Tools reference solutions file of these instances")
    args = p.parse_args()
    inst = instances(args.n, args.count, args.seed)
    ref = {s.id: s.length for s in load_tsp_solutions(args.ref)[1]}
    gaps, cpu = [], 0.0
    for iid, c in zip(inst.ids, inst.coords):
        t0 = time.process_time()
        n = len(c)
        best = None
        for s in range(n if args.starts is None else min(args.starts, n)):
            perm = start_permutation(n, s)
            d = distance_matrix(c[perm])
            tour = rotate_to_start(perm[polish(nearest_neighbour_tour(d), d)])
            length = tour_length(c, tour)
            if best is None or length < best[0]:
                best = (length, tour)
        cpu += time.process_time() - t0
        assert best is not None and not check_tour(best[1], n)
        gaps.append(best[0] / ref[iid] - 1)
    starts = "all" if args.starts is None else args.starts
    print(
        f"TSP-{args.n}: 2-opt from nearest neighbour of {starts} start cities, best kept: "
        f"mean gap {100 * np.mean(gaps):.2f}%, {cpu / len(gaps):.4f} CPU s / instance"
    )


if __name__ == "__main__":
    main()

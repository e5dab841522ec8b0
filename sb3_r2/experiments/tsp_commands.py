"""The TSP side of ``sb3-r2 generate`` and ``sb3-r2 solve`` (``--problem tsp``)."""

from __future__ import annotations

import argparse
import signal
import sys

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.runner import recording_interrupts
from sb3_r2.baselines.tsp.runner import solve_tsp_to_file
from sb3_r2.common.files import check_writable
from sb3_r2.common.interrupts import STOP_SIGNALS, is_interrupt, late_signal_line
from sb3_r2.envs.tsp import MAX_CITIES, MIN_CITIES, TSPInstanceSet, generate_coords, load_tsp_instances, save_tsp_instances

__all__ = ["generate_tsp", "solve_tsp"]


def generate_tsp(args: argparse.Namespace) -> int:
    """``sb3-r2 generate --problem tsp``: ``--count`` instances of ``--n-items`` cities uniform in the unit square."""
    if args.n_items < MIN_CITIES:
        raise ValueError(f"--n-items must be at least {MIN_CITIES} cities for a TSP instance, got {args.n_items}")
    if args.n_items > MAX_CITIES:
        raise ValueError(f"--n-items must be at most {MAX_CITIES} cities (the largest TSP instance), got {args.n_items}")
    check_writable(args.out)
    rng = np.random.default_rng(args.seed)
    coords = [generate_coords(args.n_items, rng) for _ in range(args.count)]
    ids = [f"tsp-{args.n_items}-s{args.seed}-{k}" for k in range(args.count)]
    save_tsp_instances(args.out, TSPInstanceSet(coords, ids))
    print(f"wrote {args.count} TSP instances to {args.out}")
    return 0


def solve_tsp(args: argparse.Namespace, opts: SolveOptions) -> int:
    """``sb3-r2 solve --problem tsp``: solve, check every tour, write the solutions file, print a summary."""
    if args.jobs != 1:
        raise ValueError("--jobs applies to bin packing only; TSP instances are solved in this process")
    instances = load_tsp_instances(args.instances)
    # as bin packing's solve: Ctrl-C and SIGTERM end it with one line and 130/143 while it solves, and a signal during
    # the final write waits for it (then the run succeeded: the file is whole)
    with recording_interrupts() as interrupted:
        try:
            sols = solve_tsp_to_file(args.out, instances, args.method, opts, progress=not args.quiet and len(instances) > 1)
        except BaseException as e:
            if not (interrupted or is_interrupt(e)):
                raise
            for sig in STOP_SIGNALS:  # a second Ctrl-C does not cut the message short
                signal.signal(sig, signal.SIG_IGN)
            print(f"sb3-r2 solve: interrupted; nothing was written to {args.out}", file=sys.stderr)
            return 128 + (interrupted[0] if interrupted else signal.SIGINT)
    if interrupted:
        print(late_signal_line("solve", interrupted[0], args.out), file=sys.stderr)
    lengths = np.array([s.length for s in sols])
    secs = np.array([s.seconds for s in sols])
    print(
        f"{args.method}: mean tour length {lengths.mean():.4f} (± {lengths.std():.4f}), "
        f"{secs.mean():.3f} s per instance; wrote {args.out}"
    )
    return 0

"""The TSP side of ``sb3-r2 generate`` and ``sb3-r2 solve`` (``--problem tsp``)."""

from __future__ import annotations

import argparse
import os
import signal
import sys

import numpy as np

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.runner import recording_interrupts
from sb3_r2.baselines.tsp.runner import solve_tsp_to_file, tsp_partial_path
from sb3_r2.baselines.tsp.tsplib import TSPLIBSet, is_tsplib_input, load_tsplib
from sb3_r2.common.disk_space import DiskFullError, disk_full_message, is_disk_full
from sb3_r2.common.files import check_writable
from sb3_r2.common.interrupts import STOP_SIGNALS, is_interrupt, late_signal_line
from sb3_r2.envs.tsp import (
    MAX_CITIES,
    MIN_CITIES,
    TSPInstanceSet,
    TSPSolution,
    generate_coords,
    load_tsp_instances,
    save_tsp_instances,
)

__all__ = ["generate_tsp", "load_tsp_input", "solve_tsp"]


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


def load_tsp_input(path: str) -> tuple[TSPInstanceSet, TSPLIBSet | None]:
    """The instances ``solve --problem tsp --instances PATH`` reads: a TSP instances file (JSON), or TSPLIB ``.tsp``
    input (a file, or a folder of them; :func:`~sb3_r2.baselines.tsp.tsplib.load_tsplib`), scaled into the unit
    square, with the TSPLIB instances themselves (``None`` for a JSON file)."""
    if is_tsplib_input(path):
        tsplib = load_tsplib(path)
        return tsplib.instance_set(), tsplib
    return load_tsp_instances(path), None


def solve_tsp(args: argparse.Namespace, opts: SolveOptions) -> int:
    """``sb3-r2 solve --problem tsp``: solve (``--jobs`` processes), check every tour, keep each in the partial file
    an interrupted run resumes from, write the solutions file, print a summary. TSPLIB input also gets TSPLIB's
    length of every tour and, where ``optima.json`` gives the optimum, its gap (in the file and on stdout)."""
    instances, tsplib = load_tsp_input(args.instances)
    part = tsp_partial_path(args.out)
    describe = None
    if tsplib is not None:
        by_name = tsplib.by_name()

        def describe(s: TSPSolution) -> dict:
            return by_name[s.id].describe(s.tour)

    # as bin packing's solve: Ctrl-C and SIGTERM end it with one line and 130/143 while it solves, and a signal during
    # the final write waits for it (then the run succeeded: the file is whole)
    with recording_interrupts() as interrupted:
        try:
            progress = not args.quiet and len(instances) > 1
            sols, kept = solve_tsp_to_file(
                args.out, instances, args.method, opts, progress=progress, jobs=args.jobs, describe=describe
            )
        except BaseException as e:
            if is_disk_full(e) and not isinstance(e, DiskFullError):
                left = f"solved instances are kept in {part}, the same command resumes" if os.path.exists(part) else ""
                raise DiskFullError(f"{disk_full_message(e)}; {left or 'nothing was written'}", e.errno) from None
            if not (interrupted or is_interrupt(e)):
                raise
            for sig in STOP_SIGNALS:  # a second Ctrl-C does not cut the message short
                signal.signal(sig, signal.SIG_IGN)
            if os.path.exists(part):
                line = f"solved instances are kept in {part}, the same command resumes"
            else:
                line = f"nothing was written to {args.out}"
            print(f"sb3-r2 solve: interrupted; {line}", file=sys.stderr)
            return 128 + (interrupted[0] if interrupted else signal.SIGINT)
    if interrupted:
        print(late_signal_line("solve", interrupted[0], args.out), file=sys.stderr)
    lengths = np.array([s.length for s in sols])
    secs = np.array([s.seconds for s in sols])
    more = ""
    if tsplib is not None:
        for s in sols:
            gap = f", optimum {s.extra['optimum']}, gap {100 * s.extra['gap']:.2f}%" if "gap" in s.extra else ""
            print(f"{s.id}: TSPLIB length {s.extra['tsplib_length']}{gap}")
        gaps = [s.extra["gap"] for s in sols if "gap" in s.extra]
        if gaps:
            more = f", mean gap to the optimum {100 * np.mean(gaps):.2f}% ({len(gaps)} of {len(sols)} with a known optimum)"
    print(
        f"{args.method}: mean tour length {lengths.mean():.4f} (± {lengths.std():.4f}){more}, "
        f"{secs.mean():.3f} s per instance{f' ({kept} kept from an earlier run)' if kept else ''}; wrote {args.out}"
    )
    return 0

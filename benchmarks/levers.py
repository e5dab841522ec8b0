"""Screen the self-play levers of a faster learner one at a time against the baseline recipe, at equal CPU.

Every arm trains R2Zero from scratch on one cell (default 3D-10, side 30) with the baseline recipe, PUCT-32 (the
search-training study's better recipe for the network alone, docs/search.md: 32 simulations, 50 games per
iteration searched in lockstep, percentile 75, one torch thread, CPU), plus the arm's one lever, until
``--budget-min`` minutes of process CPU time are spent (:class:`~sb3_r2.common.callbacks.StopTrainingOnTimeBudget`,
``clock="cpu"``, which a busy machine barely changes). The network is saved whenever another ``--snapshot-min`` CPU
minutes have passed; afterwards every snapshot plays ``r2-net`` (the network alone, greedy, full candidate set) on
a fixed validation set generated with a seed of its own (``--val-seed``), and the table reports r2-net at each
snapshot budget and the games played per CPU minute.

The arms (:data:`ARMS`), each one R2Zero setting (``sb3-r2 train`` flag) away from the baseline::

    nice -n 5 python benchmarks/levers.py --out-dir runs/levers --jobs 7        # all arms, then the table
    python benchmarks/levers.py --out-dir runs/levers --arm mirror               # one arm
    python benchmarks/levers.py --out-dir runs/levers --report                   # the table only

Each run lives in ``OUT/{arm}-seed{seed}/``: ``train.json`` (settings, iterations, games, CPU and wall seconds,
snapshots), ``snapshots/*.zip`` and ``eval.json``. A finished run is skipped; a killed one starts again. The table
goes to ``--results-dir`` (default ``docs/results``) as ``levers.csv`` and ``levers.md``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from search_inference import make_instances, markdown_table, write_csv, write_text  # noqa: E402

#: arm name -> the R2Zero settings it changes from the baseline recipe
ARMS: dict[str, dict[str, Any]] = {
    "baseline": {},
    "expert": {"selfplay_rollout_mix": 0.5},
    "expert-0.25": {"selfplay_rollout_mix": 0.25},
    "expert-incumbent": {"selfplay_rollout_mix": 0.5, "selfplay_incumbent": True},
    "mirror": {"mirror_augment": True},
    "replay-4x": {"gradient_steps": 200},
    "self-competition": {"self_competition": True},
    "reanalyse": {"reanalyse_fraction": 0.25, "reanalyse_simulations": 8},
}
#: the baseline recipe (PUCT-32, docs/search.md)
BASELINE = {"n_simulations": 32, "episodes_per_iteration": 50, "n_parallel_games": 50, "percentile": 75.0, "n_threads": 1}


def run_settings(args: argparse.Namespace, arm: str, seed: int) -> dict[str, Any]:
    return {
        "arm": arm,
        "levers": ARMS[arm],
        "dim": args.dim,
        "n_items": args.n_items,
        "side": args.side,
        "seed": seed,
        "budget_s": args.budget_min * 60.0,
        "snapshot_s": args.snapshot_min * 60.0,
        **BASELINE,
    }


def read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        raise ValueError(f"{path} is not a record of this script ({e}); remove it to redo the run") from None


def train_run(folder: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """Train one arm (or return its record when it is done)."""
    import gymnasium as gym
    from stable_baselines3.common.callbacks import BaseCallback

    import sb3_r2  # noqa: F401  (registers the envs)
    from sb3_r2.common.callbacks import StopTrainingOnTimeBudget
    from sb3_r2.common.files import atomic_path, write_json_atomic
    from sb3_r2.experiments.train_env import selfplay_rollout_for
    from sb3_r2.r2zero import R2Zero

    record = read_json(folder / "train.json")
    if record is not None and record.get("done"):
        if {k: record.get(k) for k in settings} != settings:
            raise ValueError(f"{folder} holds a run with other settings; remove it or use another --out-dir")
        return record
    shutil.rmtree(folder / "snapshots", ignore_errors=True)  # a killed run starts again
    (folder / "snapshots").mkdir(parents=True)
    env = gym.make(f"sb3_r2:BinPack{settings['dim']}D-v0", n_items=settings["n_items"], side=settings["side"])
    recipe = {k: settings[k] for k in BASELINE}
    model = R2Zero(
        "SetPolicy", env, seed=settings["seed"], device="cpu", selfplay_rollout=selfplay_rollout_for(env), **recipe,
        **settings["levers"],
    )
    budget = StopTrainingOnTimeBudget(settings["budget_s"], clock="cpu")
    snaps: list[dict[str, Any]] = []

    def snapshot(cpu_s: float, name: str) -> None:
        with atomic_path(folder / "snapshots" / name) as tmp:
            model.save(tmp)
        snaps.append({"iteration": model._iteration, "cpu_s": cpu_s, "games": model._episode_num, "path": name})

    snapshot(0.0, "iter-000000.zip")

    class Snapshots(BaseCallback):
        """At iteration boundaries: a snapshot whenever another ``snapshot_s`` of CPU has passed."""

        def _on_rollout_start(self) -> None:
            spent = budget.spent
            if model._iteration and spent >= (len(snaps)) * settings["snapshot_s"]:
                snapshot(spent, f"iter-{model._iteration:06d}.zip")

        def _on_step(self) -> bool:
            return True

    t0 = time.perf_counter()
    model.learn(10**12, callback=[budget, Snapshots()])
    spent, wall = budget.spent, time.perf_counter() - t0
    snapshot(spent, "final.zip")
    record = {
        **settings,
        "done": True,
        "iterations": model._iteration,
        "games": model._episode_num,
        "spent_s": spent,
        "wall_s": wall,
        "snapshots": snaps,
    }
    write_json_atomic(folder / "train.json", record, indent=1)
    env.close()
    return record


def evaluate_run(folder: Path, record: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """r2-net on the validation set at every snapshot (resumable)."""
    from sb3_r2.baselines import SolveOptions
    from sb3_r2.baselines.runner import solve_instances
    from sb3_r2.common.files import write_json_atomic

    key = {"val_count": args.val_count, "val_seed": args.val_seed}
    done = read_json(folder / "eval.json")
    if done is None or done.get("settings") != key:
        done = {"settings": key, "r2_net": {}}
    inst = make_instances(record["dim"], record["n_items"], args.val_count, args.val_seed, record["side"])
    for snap in record["snapshots"]:
        if snap["path"] in done["r2_net"]:
            continue
        sols = solve_instances(inst, "r2-net", SolveOptions(model=str(folder / "snapshots" / snap["path"])))
        done["r2_net"][snap["path"]] = float(np.mean([s.reward for s in sols]))
        write_json_atomic(folder / "eval.json", done, indent=1)
    return done


def at_budget(record: dict[str, Any], ev: dict[str, Any], cpu_min: float) -> float | None:
    """r2-net of the last snapshot taken at or before ``cpu_min`` CPU minutes (``None`` before the first)."""
    best = None
    for snap in record["snapshots"]:
        if snap["cpu_s"] <= cpu_min * 60 + 1e-6 and snap["path"] in ev["r2_net"]:
            best = ev["r2_net"][snap["path"]]
    return best


def report(args: argparse.Namespace) -> int:
    marks = [m for m in args.report_at if m <= args.budget_min]
    rows, body = [], []
    base: dict[int, dict[Any, float | None]] = {}  # per seed: the baseline's r2-net at each mark
    for arm in args.arms:
        for seed in args.seeds:
            folder = args.out_dir / f"{arm}-seed{seed}"
            record, ev = read_json(folder / "train.json"), read_json(folder / "eval.json")
            if not (record and record.get("done") and ev):
                print(f"{folder.name}: not finished, left out")
                continue
            values = {m: at_budget(record, ev, m) for m in marks}
            final = ev["r2_net"].get("final.zip")
            if arm == "baseline":
                base[seed] = {**values, "final": final}
            row = {
                "arm": arm,
                "seed": seed,
                "levers": json.dumps(record["levers"], sort_keys=True),
                "iterations": record["iterations"],
                "games": record["games"],
                "cpu_min": round(record["spent_s"] / 60, 2),
                "wall_min": round(record["wall_s"] / 60, 1),
                "games_per_cpu_min": round(record["games"] / (record["spent_s"] / 60), 1),
                **{f"r2_net_{m:g}min": None if v is None else round(v, 4) for m, v in values.items()},
                "r2_net_final": None if final is None else round(final, 4),
            }
            rows.append(row)
    if not rows:
        print("no finished run")
        return 1
    for row in rows:
        cells = [row[f"r2_net_{m:g}min"] for m in marks] + [row["r2_net_final"]]
        shown = []
        for m, c in zip([*marks, "final"], cells):
            ref = base.get(row["seed"], {}).get(m)
            delta = "" if c is None or ref is None or row["arm"] == "baseline" else f" ({c - ref:+.3f})"
            shown.append("n/a" if c is None else f"{c:.4f}{delta}")
        body.append([row["arm"], row["levers"], row["seed"], row["games"], row["games_per_cpu_min"], *shown])
    columns = list(rows[0])
    write_csv(args.results_dir / "levers.csv", rows, columns)
    header = ["arm", "settings", "seed", "games", "games / CPU min", *[f"r2-net at {m:g} CPU min" for m in marks]]
    header.append(f"r2-net at the end ({args.budget_min:g} CPU min)")
    text = (
        f"{args.dim}D-{args.n_items} side {args.side} from scratch, {args.budget_min:g} CPU minutes per run, baseline "
        f"PUCT-32; validation set: {args.val_count} instances, seed {args.val_seed}; r2-net = the network alone, "
        "greedy (in brackets: minus the baseline's of the same seed at the same CPU)\n\n" + markdown_table(header, body)
    )
    write_text(args.results_dir / "levers.md", text)
    print(text)
    return 0


def games_per_second(args: argparse.Namespace) -> int:
    """Self-play games per second (wall) and per learner CPU second with 1 and 2 Ray workers, the baseline recipe and
    the default ``chunk_games`` (two chunks of 25 games per iteration), ``--gps-iterations`` iterations each."""
    import gymnasium as gym
    import ray

    import sb3_r2  # noqa: F401  (registers the envs)
    from sb3_r2.r2zero import R2Zero

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    rows = []
    for workers in (1, 2):
        env = gym.make(f"sb3_r2:BinPack{args.dim}D-v0", n_items=args.n_items, side=args.side)
        model = R2Zero("SetPolicy", env, seed=0, device="cpu", n_workers=workers, **BASELINE)
        model.learn(args.n_items * 50)  # the first iteration starts the workers and compiles: not timed
        w0, c0, g0 = time.perf_counter(), time.process_time(), model._episode_num
        model.learn(args.gps_iterations * args.n_items * 50, reset_num_timesteps=False)
        wall, games = time.perf_counter() - w0, model._episode_num - g0
        rows.append({"workers": workers, "games": games, "wall_s": round(wall, 1), "games_per_s": round(games / wall, 2)})
        rows[-1]["learner_cpu_s"] = round(time.process_time() - c0, 1)
        print(rows[-1], flush=True)
    ray.shutdown()
    print(markdown_table(list(rows[0]), [list(r.values()) for r in rows]))
    return 0


def one_run(args: argparse.Namespace, arm: str, seed: int) -> int:
    folder = args.out_dir / f"{arm}-seed{seed}"
    record = train_run(folder, run_settings(args, arm, seed))
    ev = evaluate_run(folder, record, args)
    print(f"{folder.name}: {record['games']} games, {record['spent_s'] / 60:.2f} CPU min, r2-net {ev['r2_net']}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out-dir", type=Path, required=True, help="the runs' folders")
    p.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS), help="arms to run (default: all)")
    p.add_argument("--arm", choices=list(ARMS), default=None, help="run this one arm (with --seed) and nothing else")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dim", type=int, choices=(2, 3), default=3)
    p.add_argument("--n-items", type=int, default=10)
    p.add_argument("--side", type=int, default=30)
    p.add_argument("--budget-min", type=float, default=15.0, help="CPU minutes per run (default: 15, the issue's)")
    p.add_argument("--snapshot-min", type=float, default=1.0, help="CPU minutes between snapshots (default: 1)")
    p.add_argument("--report-at", type=float, nargs="+", default=[1, 2, 5, 15, 30, 60], help="CPU minutes of the table")
    p.add_argument("--val-count", type=int, default=100, help="validation instances (default: 100)")
    p.add_argument("--val-seed", type=int, default=4242, help="seed of the validation set (default: 4242)")
    p.add_argument("--jobs", type=int, default=1, help="runs at once, each its own process (default: 1)")
    p.add_argument("--results-dir", type=Path, default=Path(__file__).resolve().parent.parent / "docs" / "results")
    p.add_argument("--report", action="store_true", help="only write the table of the finished runs")
    p.add_argument("--games-per-second", action="store_true", help="only measure self-play games/s with 1 and 2 workers")
    p.add_argument("--gps-iterations", type=int, default=2, help="timed iterations per worker count (default: 2)")
    args = p.parse_args(argv)
    if args.budget_min <= 0 or args.snapshot_min <= 0 or args.val_count < 1 or args.jobs < 1:
        print("levers.py: --budget-min, --snapshot-min, --val-count and --jobs must be positive", file=sys.stderr)
        return 2
    if args.games_per_second:
        return games_per_second(args)
    if args.arm is not None:
        return one_run(args, args.arm, args.seed)
    if not args.report:
        flags = ["--out-dir", str(args.out_dir), "--dim", str(args.dim), "--n-items", str(args.n_items)]
        flags += ["--side", str(args.side), "--budget-min", str(args.budget_min), "--snapshot-min", str(args.snapshot_min)]
        flags += ["--val-count", str(args.val_count), "--val-seed", str(args.val_seed)]
        todo = [(arm, seed) for arm in args.arms for seed in args.seeds]
        running: list[tuple[str, subprocess.Popen]] = []
        failed = []
        while todo or running:
            while todo and len(running) < args.jobs:
                arm, seed = todo.pop(0)
                cmd = [sys.executable, str(Path(__file__).resolve()), "--arm", arm, "--seed", str(seed), *flags]
                running.append((f"{arm}-seed{seed}", subprocess.Popen(cmd)))
            time.sleep(2)
            for name, proc in list(running):
                if proc.poll() is not None:
                    running.remove((name, proc))
                    if proc.returncode:
                        failed.append(name)
        if failed:
            print(f"levers.py: failed runs: {', '.join(failed)}", file=sys.stderr)
    return report(args)


if __name__ == "__main__":
    sys.exit(main())

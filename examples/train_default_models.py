"""Train the shipped default models ``sb3_r2/models/binpack{2,3}d_10.zip`` (10 items, side 10).

Reproducible (CPU, one torch thread, fixed seed)::

    nice -n 5 python examples/train_default_models.py --dim 2
    nice -n 5 python examples/train_default_models.py --dim 3

The paper's setting (300 simulations, 50 games per iteration) is too slow for a 2-core machine within
half an hour; these defaults train with fewer simulations per move and evaluate with more (see
docs/r2zero.md for the figures). Progress goes to stdout.

Evaluate a model with MCTS on an instances file (batched: 50 instances searched in lockstep)::

    sb3-r2 generate --dim 2 --n-items 10 --count 100 --seed 12345 --out test2d.json
    python examples/train_default_models.py --dim 2 --evaluate test2d.json --simulations 300
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import torch as th

import sb3_r2  # noqa: F401
from sb3_r2.r2zero import R2Zero

SETTINGS = {
    # dim: (total_timesteps, n_simulations, episodes_per_iteration)
    2: (120_000, 32, 50),
    3: (60_000, 32, 50),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dim", type=int, choices=(2, 3), required=True)
    p.add_argument("--total-timesteps", type=int, default=None)
    p.add_argument("--simulations", type=int, default=None)
    p.add_argument("--episodes-per-iteration", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="default: sb3_r2/models/binpack{dim}d_10.zip")
    p.add_argument("--tensorboard-log", default=None)
    p.add_argument("--evaluate", default=None, help="instances file: evaluate the model (--out) instead of training")
    p.add_argument("--model", default=None, help="model to evaluate (default: the shipped one)")
    args = p.parse_args()
    th.set_num_threads(1)
    if args.evaluate:
        evaluate(args)
        return
    steps, sims, games = SETTINGS[args.dim]
    env = gym.make(f"sb3_r2:BinPack{args.dim}D-v0", n_items=10)
    model = R2Zero(
        "SetPolicy",
        env,
        n_simulations=args.simulations or sims,
        episodes_per_iteration=args.episodes_per_iteration or games,
        n_parallel_games=50,
        percentile=75.0,
        seed=args.seed,
        device="cpu",
        verbose=1,
        tensorboard_log=args.tensorboard_log,
    )
    out = Path(args.out or Path(__file__).resolve().parents[1] / "sb3_r2" / "models" / f"binpack{args.dim}d_10.zip")
    t0 = time.time()
    try:
        model.learn(args.total_timesteps or steps, log_interval=5)
    except KeyboardInterrupt:
        print("interrupted: saving the model as it is")
    model.save(out)
    print(f"trained for {time.time() - t0:.0f} s, {model.num_timesteps} moves; wrote {out}")


def evaluate(args: argparse.Namespace) -> None:
    import numpy as np

    from sb3_r2.envs.instances import load_instances
    from sb3_r2.r2zero.inference import load_model

    inst = load_instances(args.evaluate)
    model = load_model(args.model, inst.dim)
    sims = args.simulations or 300
    t0 = time.time()
    res = model.solve(inst.items, n_simulations=sims)
    r = np.array([x["reward"] for x in res])
    print(
        f"r2 ({sims} simulations): mean reward {r.mean():.4f} (± {r.std():.4f}), optimal {np.mean(r >= 1 - 1e-9):.0%}, "
        f"{(time.time() - t0) / len(r):.2f} s per instance"
    )


if __name__ == "__main__":
    main()

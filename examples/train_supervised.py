"""Train the shipped supervised models ``sb3_r2/models/supervised{2,3}d_10.zip`` (appendix B, "Supervised Learning").

Reproducible (CPU, one torch thread, fixed seeds)::

    nice -n 15 python examples/train_supervised.py --dim 2
    nice -n 15 python examples/train_supervised.py --dim 3

Each trains the R2 network's policy head on the optimal (state, action) pairs of generated instances
(see :mod:`sb3_r2.baselines.supervised`), saves it in the R2Zero model format, then reports its greedy
mean reward and optimality on ``--test-count`` fresh instances ``generate(dim, 10, 10, seed)`` drawn from
``--test-seed`` (distinct from the training seeds).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch as th

from sb3_r2.baselines.supervised import DEFAULT_TRAIN, train_supervised
from sb3_r2.envs.generator import generate
from sb3_r2.r2zero.inference import greedy_packing

#: dim -> (n_instances, epochs) of the shipped models (a few minutes each on a 2-core CPU)
SETTINGS = {2: (4000, 8), 3: (2500, 6)}
TEST_SEED = 20_240_601


def evaluate(model, dim: int, count: int, seed: int) -> np.ndarray:
    """Greedy rewards on ``count`` fresh 10-item instances from ``np.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    return np.array([greedy_packing(model, generate(dim, 10, 10, rng), dim)[2] for _ in range(count)])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dim", type=int, choices=(2, 3), required=True)
    p.add_argument("--instances", type=int, default=None, help="training instances (default: per dim)")
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=DEFAULT_TRAIN["batch_size"])
    p.add_argument("--learning-rate", type=float, default=DEFAULT_TRAIN["learning_rate"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--test-seed", type=int, default=TEST_SEED)
    p.add_argument("--test-count", type=int, default=100)
    p.add_argument("--out", default=None, help="default: sb3_r2/models/supervised{dim}d_10.zip")
    args = p.parse_args()
    th.set_num_threads(1)
    th.manual_seed(args.seed)
    n_inst, epochs = SETTINGS[args.dim]
    t0 = time.time()
    model = train_supervised(
        args.dim,
        n_instances=args.instances or n_inst,
        epochs=args.epochs or epochs,
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        seed=args.seed,
        verbose=1,
    )
    out = Path(args.out or Path(__file__).resolve().parents[1] / "sb3_r2" / "models" / f"supervised{args.dim}d_10.zip")
    model.save(out)
    info = model.supervised_info
    print(f"trained on {info['pairs']} pairs in {time.time() - t0:.0f} s; wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
    r = evaluate(model, args.dim, args.test_count, args.test_seed)
    print(
        f"test ({args.test_count} instances, seed {args.test_seed}): mean reward {r.mean():.4f} (± {r.std():.4f}), "
        f"optimal {100 * np.isclose(r, 1.0).mean():.0f}%"
    )


if __name__ == "__main__":
    main()

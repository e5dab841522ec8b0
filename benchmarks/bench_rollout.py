"""Speed of a roll-out policy (``--rollout``, default ``ep``: :func:`sb3_r2.baselines.ep_rollout.ep_complete`) on
search-like leaves.

Example (the numbers of the roll-out kernel's commit)::

    .venv/bin/python benchmarks/bench_rollout.py --dim 3 --items 50 --side 30 --count 4
    .venv/bin/python benchmarks/bench_rollout.py --dim 2 --items 30 --side 30 --count 4 --rollout guillotine

Each of ``--count`` generated instances is played once to the end by uniformly random legal moves of
:class:`~sb3_r2.envs.binpack.BinPackEnv`; the state before every move is a leaf (prefixes of 0 to ``N - 1``
items, as a search meets them), and each leaf is completed ``--repeat`` times. One tiny roll-out runs first so
that compilation (numba) is not timed. Prints the mean process CPU time (``time.process_time``) per roll-out and the
mean reward ``C*/C`` of the completions.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from sb3_r2.baselines import ROLLOUTS
from sb3_r2.baselines.rollouts import make_rollout
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import from_internal, packing_reward


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dim", type=int, choices=(2, 3), default=3)
    p.add_argument("--items", type=int, default=50)
    p.add_argument("--side", type=int, default=30)
    p.add_argument("--count", type=int, default=4, help="instances (default: 4)")
    p.add_argument("--repeat", type=int, default=3, help="roll-outs per leaf (default: 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-support", action="store_true", help="roll out without the support rule")
    p.add_argument("--rollout", choices=ROLLOUTS, default="ep", help="the roll-out policy (default: ep)")
    return p.parse_args(argv)


def leaves(dim: int, n: int, side: int, count: int, seed: int) -> list[tuple]:
    """``ep_complete``'s arguments at every state of one random episode per instance."""
    rng = np.random.default_rng(seed)
    env = BinPackEnv.sized_for(dim, n)
    out = []
    for _ in range(count):
        items = generate(dim, n, side, rng)
        env.reset(options={"items": items})
        for _ in range(n):
            st = env.get_state()
            placed = np.flatnonzero(st.placed)
            placed = placed[np.argsort(st.order[placed], kind="stable")]
            out.append((items, from_internal(st.pos, dim), from_internal(st.size, dim), placed))
            env.step(int(rng.integers(env.action_masks().sum())))
    return out


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    support = not args.no_support
    complete = make_rollout(args.rollout, args.dim, support=support).complete
    todo = leaves(args.dim, args.items, args.side, args.count, args.seed)
    tiny = generate(args.dim, 3, 4, 0)
    complete(tiny, np.zeros_like(tiny), np.zeros_like(tiny), np.zeros(0, np.int64))
    t0 = time.process_time()
    for _ in range(args.repeat):
        for items, pos, size, placed in todo:
            complete(items, pos, size, placed)
    spent = time.process_time() - t0
    calls = args.repeat * len(todo)
    reward = np.mean([packing_reward(items, *complete(items, pos, size, placed)) for items, pos, size, placed in todo])
    print(
        f"{args.rollout} {args.dim}D-{args.items} side {args.side} support={support}: {calls} roll-outs, "
        f"{1000 * spent / calls:.3f} ms CPU per roll-out, mean reward {reward:.4f}"
    )


if __name__ == "__main__":
    main()

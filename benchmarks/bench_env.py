"""Environment speed: random legal play, candidate counts, and env-step time against network time.

    python benchmarks/bench_env.py                     # 2D and 3D at 10/20/30/50 items
    python benchmarks/bench_env.py --dims 3 --sizes 20 --episodes 20

For every (dim, n_items) it plays random legal episodes and reports steps/s, candidates per state
(mean, max, and how often the pruning to ``max_candidates`` cut the set), then evaluates the networks
on the same observations (one torch thread, as in search): R2Zero's default ``SetPolicy`` (``net``) and
``AttentionSetPolicy`` (``attn``, issue #14), through ``evaluate_numpy``, the MCTS leaf evaluator. Network times are
process CPU time per state, the best of three passes over the same 256 states, at batch 1 and per state in batches
of 32 (what batched search sees). ``env/net`` is env-step time divided by SetPolicy's time per state. Target: at most
1, so that the environment is not the bottleneck of search.

``playout ms`` is one whole random game from the empty bin with ``BinPackEnv.random_playout`` (plain
MCTS's roll-out), ``stepped ms`` the same game played through ``env.step`` (``stepped_playout``, the
roll-out of simulators without ``random_playout``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th

from sb3_r2.envs import BinPackEnv
from sb3_r2.search.mcts import stepped_playout


def make_net(env: BinPackEnv, policy_name: str = "SetPolicy"):
    """``f(obs_batch)`` evaluating an R2Zero policy's MCTS leaf evaluator (``evaluate_numpy``) on observations."""
    from sb3_r2.r2zero import R2Zero

    policy = R2Zero(policy_name, env, device="cpu", seed=0).policy
    key = policy.item_key

    def run(batch):
        items = None if key is None else np.stack([o[key] for o in batch])
        policy.evaluate_numpy(np.stack([o["actions"] for o in batch]), np.stack([o["action_mask"] for o in batch]), items)

    return run, policy_name


def time_net(run, sample: list) -> tuple[float, float]:
    """Process CPU seconds per state at batch 1 and in batches of 32 (NaN with fewer than 32 states), best of 3."""
    run(sample[:1])
    batches = [sample[i : i + 32] for i in range(0, len(sample) - 31, 32)]
    t1 = t32 = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        for o in sample:
            run([o])
        t1 = min(t1, (time.process_time() - t0) / len(sample))
        if batches:
            t0 = time.process_time()
            for b in batches:
                run(b)
            t32 = min(t32, (time.process_time() - t0) / (32 * len(batches)))
    return t1, t32 if batches else float("nan")


def bench(dim: int, n_items: int, episodes: int, seed: int, *, attention: bool = True) -> dict[str, float]:
    env = BinPackEnv(dim=dim, n_items=n_items)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)  # compile the kernel outside the timing
    observations, counts, raw, starts = [], [], [], []
    steps, t_env = 0, 0.0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        starts.append(env.get_state())
        done = False
        while not done:
            legal = np.flatnonzero(obs["action_mask"])
            counts.append(len(legal))
            raw.append(env.get_state().n_raw_candidates)
            observations.append(obs)
            a = int(rng.choice(legal))
            t0 = time.perf_counter()
            obs, _, done, _, _ = env.step(a)
            t_env += time.perf_counter() - t0
            steps += 1
    run, name = make_net(env)
    sample = [observations[i] for i in rng.choice(len(observations), size=min(256, len(observations)), replace=False)]
    t_net1, t_net32 = time_net(run, sample)
    t_attn1, t_attn32 = time_net(make_net(env, "AttentionSetPolicy")[0], sample) if attention else (float("nan"),) * 2
    t0 = time.perf_counter()
    for state in starts:
        env.random_playout(state, rng)
    t_playout = (time.perf_counter() - t0) / len(starts)
    t0 = time.perf_counter()
    for state in starts:
        stepped_playout(env, state, rng)
    t_stepped = (time.perf_counter() - t0) / len(starts)
    step = t_env / steps
    return {
        "steps/s": 1.0 / step,
        "step ms": 1e3 * step,
        "cand mean": float(np.mean(counts)),
        "cand max": float(np.max(counts)),
        "raw max": float(np.max(raw)),
        "pruned %": 100.0 * float(np.mean(np.array(raw) > env.max_candidates)),
        "K": float(env.max_candidates),
        "net ms (B=1)": 1e3 * t_net1,
        "net ms/state (B=32)": 1e3 * t_net32,
        "attn ms (B=1)": 1e3 * t_attn1,
        "attn ms/state (B=32)": 1e3 * t_attn32,
        "env/net B=1": step / t_net1,
        "env/net B=32": step / t_net32,
        "playout ms": 1e3 * t_playout,
        "stepped ms": 1e3 * t_stepped,
        "net": name,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 30, 50])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (default: 1, as R2Zero's search uses)")
    p.add_argument("--no-attention", action="store_true", help="leave out the AttentionSetPolicy columns")
    args = p.parse_args()
    th.set_num_threads(args.threads)
    cols = ["steps/s", "step ms", "cand mean", "cand max", "raw max", "pruned %", "K", "net ms (B=1)",
            "net ms/state (B=32)", "attn ms (B=1)", "attn ms/state (B=32)", "env/net B=1", "env/net B=32",
            "playout ms", "stepped ms"]  # fmt: skip
    if args.no_attention:
        cols = [c for c in cols if not c.startswith("attn")]
    print(f"torch threads: {th.get_num_threads()}")
    print("| env | " + " | ".join(cols) + " | net |")
    print("|---" * (len(cols) + 2) + "|")
    for dim in args.dims:
        for n in args.sizes:
            r = bench(dim, n, args.episodes, args.seed, attention=not args.no_attention)
            cells = [f"{r[c]:.0f}" if c in ("steps/s", "K", "cand max", "raw max") else f"{r[c]:.2f}" for c in cols]
            print(f"| {dim}D-{n} | " + " | ".join(cells) + f" | {r['net']} |", flush=True)


if __name__ == "__main__":
    main()

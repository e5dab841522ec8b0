"""Environment speed: random legal play, candidate counts, and env-step time against network time.

    python benchmarks/bench_env.py                     # 2D and 3D at 10/20/30/50 items
    python benchmarks/bench_env.py --dims 3 --sizes 20 --episodes 20

For every (dim, n_items) it plays random legal episodes and reports steps/s, candidates per state
(mean, max, and how often the pruning to ``max_candidates`` cut the set), then evaluates the network
on the same observations: R2Zero's ``SetPolicy`` if it is importable, else a stand-in of the same size
(shared 2x128 candidate MLP, mean+max pooling, per-candidate and value heads). ``env/net`` is env-step
time divided by the network's time per state, at batch 1 and per state in batches of 32 (what batched
search sees). Target: at most 1, so that the environment is not the bottleneck of search.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th
from torch import nn

from sb3_r2.envs import BinPackEnv


class StandInSetNet(nn.Module):
    """Same shape of work as SetPolicy's forward pass (used only if SetPolicy is not importable)."""

    def __init__(self, n_features: int, hidden: int = 128) -> None:
        super().__init__()
        self.phi = nn.Sequential(nn.Linear(n_features, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(3 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))
        self.value = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1), nn.Tanh())

    def forward(self, actions: th.Tensor, mask: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        m = int(mask.sum(1).max())
        actions, mask = actions[:, :m], mask[:, :m]
        h = self.phi(actions)
        w = mask.unsqueeze(-1).float()
        mean = (h * w).sum(1) / w.sum(1).clamp(min=1)
        mx = h.masked_fill(~mask.unsqueeze(-1), -1e9).max(1).values
        g = th.cat([mean, mx], -1)
        logits = self.head(th.cat([h, g.unsqueeze(1).expand(-1, m, -1)], -1)).squeeze(-1)
        return logits.masked_fill(~mask, -1e9), self.value(g).squeeze(-1)


def make_net(env: BinPackEnv):
    """``f(obs_batch) -> None`` evaluating the network on a list of observations."""
    try:
        from sb3_r2.r2zero.policies import SetPolicy  # noqa: F401

        from sb3_r2.r2zero import R2Zero

        model = R2Zero("SetPolicy", env, device="cpu")
        policy = model.policy

        def run(batch):
            obs = {k: th.as_tensor(np.stack([o[k] for o in batch])) for k in batch[0]}
            with th.no_grad():
                policy.evaluate_batch(obs) if hasattr(policy, "evaluate_batch") else policy.forward(obs)

        return run, "SetPolicy"
    except Exception:  # noqa: BLE001 - any failure means we time the stand-in
        net = StandInSetNet(env.action_features).eval()

        def run(batch):
            a = th.as_tensor(np.stack([o["actions"] for o in batch]))
            m = th.as_tensor(np.stack([o["action_mask"] for o in batch]))
            with th.no_grad():
                net(a, m)

        return run, "stand-in"


def bench(dim: int, n_items: int, episodes: int, seed: int) -> dict[str, float]:
    env = BinPackEnv(dim=dim, n_items=n_items)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)  # compile the kernel outside the timing
    observations, counts, raw = [], [], []
    steps, t_env = 0, 0.0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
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
    run(sample[:1])
    t0 = time.perf_counter()
    for o in sample:
        run([o])
    t_net1 = (time.perf_counter() - t0) / len(sample)
    batches = [sample[i : i + 32] for i in range(0, len(sample) - 31, 32)]
    t0 = time.perf_counter()
    for b in batches:
        run(b)
    t_net32 = (time.perf_counter() - t0) / (32 * len(batches))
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
        "env/net B=1": step / t_net1,
        "env/net B=32": step / t_net32,
        "net": name,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 30, 50])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    cols = ["steps/s", "step ms", "cand mean", "cand max", "raw max", "pruned %", "K", "net ms (B=1)",
            "net ms/state (B=32)", "env/net B=1", "env/net B=32"]  # fmt: skip
    print(f"torch threads: {th.get_num_threads()}")
    print("| env | " + " | ".join(cols) + " | net |")
    print("|---" * (len(cols) + 2) + "|")
    for dim in args.dims:
        for n in args.sizes:
            r = bench(dim, n, args.episodes, args.seed)
            cells = [f"{r[c]:.0f}" if c in ("steps/s", "K", "cand max", "raw max") else f"{r[c]:.2f}" for c in cols]
            print(f"| {dim}D-{n} | " + " | ".join(cells) + f" | {r['net']} |", flush=True)


if __name__ == "__main__":
    main()

"""Search-side levers of ``sb3-r2 solve --method r2`` at equal CPU time (issue #16; docs/search_levers.md).

On ``--count`` generated 3D instances (``sb3-r2 generate --dim 3 --n-items N --side S --seed SEED`` draws them the
same way), with the shipped 3D model, every arm solves the set through the library's ``r2`` method (the path of
``sb3-r2 solve``: :func:`sb3_r2.baselines.runner.solve_instances`, every packing checked for feasibility, its reward
``C*/C`` recomputed from the packing):

* ``baseline``: PUCT with ``--simulations`` (300) per move, the played path (``--no-incumbent``; the default before);
* ``incumbent``: the same search, answering with the best complete packing any simulation reached (now the default);
* ``mix``: leaf values ``(1 - lambda) v_net + lambda z`` from one ep greedy roll-out per leaf (``--rollout-mix``), at
  fewer simulations so that the CPU time per instance matches the baseline's (the per-simulation cost of each
  lambda is calibrated first on two instances at 30 simulations);
* ``mix+incumbent``: both, at the same reduced simulations (the roll-outs' completions compete for the answer);
* ``ep``: ``--method ep --starts 16 --beam 16`` for reference;
* lockstep throughput: ``--lockstep-count`` instances at ``--lockstep-simulations`` per move, ``--trees`` 1, 8, 32.

Times are process CPU seconds (the machine is shared, wall time says little) and wall seconds, per instance.
Each finished arm is saved in ``--out`` (default ``docs/results/search_levers.json``; an arm already there is not
run again), and the markdown tables of docs/search_levers.md are printed. The measurement of docs/search_levers.md
ran as two processes side by side, then merged::

    python benchmarks/search_levers.py --arms baseline incumbent ep lockstep --out docs/results/search_levers_a.json
    python benchmarks/search_levers.py --arms mix mix+incumbent --mix 0.5 1.0 --out docs/results/search_levers_b.json
    python benchmarks/search_levers.py --report docs/results/search_levers_a.json docs/results/search_levers_b.json

    python benchmarks/search_levers.py --count 2 --simulations 10 --lockstep-count 4 --out /tmp/x.json   # a quick look
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def make_instances(dim: int, n_items: int, count: int, seed: int, side: int) -> Any:
    """The instances ``sb3-r2 generate --dim DIM --n-items N --count COUNT --seed SEED --side SIDE`` writes."""
    from sb3_r2.envs.generator import generate
    from sb3_r2.envs.instances import InstanceSet

    rng = np.random.default_rng(seed)
    items = [generate(dim, n_items, side, rng) for _ in range(count)]
    return InstanceSet(dim, items, [f"{dim}d-{n_items}-s{seed}-{k}" for k in range(count)])


def run(instances: Any, method: str, opts: Any) -> dict[str, Any]:
    """Solve every instance (``sb3_r2.baselines.runner.solve_instances``); rewards and CPU/wall seconds per instance."""
    from sb3_r2.baselines.runner import solve_instances

    c0, w0 = time.process_time(), time.perf_counter()
    sols = solve_instances(instances, method, opts)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    r = np.array([s.reward for s in sols])
    sources = [s.extra.get("source") for s in sols]
    return {
        "rewards": r.tolist(),
        "mean_reward": float(r.mean()),
        "std_reward": float(r.std()),
        "cpu_s": cpu / len(sols),
        "wall_s": wall / len(sols),
        "sources": {k: sources.count(k) for k in set(sources) if k is not None},
    }


ARMS = ("baseline", "incumbent", "mix", "mix+incumbent", "ep", "lockstep")


def _save(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def report(data: dict[str, Any]) -> None:
    """The markdown tables of docs/search_levers.md from the merged results."""
    rows, lockstep = data["arms"], data["lockstep"]
    base_name = next((k for k in rows if k.startswith("baseline")), None)  # a run of other arms only has none
    base_r = None if base_name is None else np.array(rows[base_name]["rewards"])
    ep_r = np.array(rows["ep --starts 16 --beam 16"]["rewards"]) if "ep --starts 16 --beam 16" in rows else None
    print("| arm | simulations | mean reward (± std) | wins / ties / losses vs baseline | wins / losses vs ep | CPU s |")
    print("|---|---|---|---|---|---|")
    for name, res in rows.items():
        r = np.array(res["rewards"])
        vs_ep = "-" if ep_r is None else f"{int((r > ep_r + 1e-12).sum())} / {int((r < ep_r - 1e-12).sum())}"
        sims = "-" if name.startswith("ep") else res["simulations"]
        wtl = "-"
        if base_r is not None:
            win, loss = int((r > base_r + 1e-12).sum()), int((r < base_r - 1e-12).sum())
            wtl = f"{win} / {len(r) - win - loss} / {loss}"
        mean = f"{res['mean_reward']:.4f} (± {res['std_reward']:.4f})"
        print(f"| {name} | {sims} | {mean} | {wtl} | {vs_ep} | {res['cpu_s']:.2f} |")
    if lockstep:
        same = len({tuple(v["rewards"]) for v in lockstep.values()}) == 1
        print()
        print(f"| trees | instances per CPU s | instances per wall s | mean reward |  (same packings for all: {same})")
        print("|---|---|---|---|")
        for trees, res in lockstep.items():
            per_cpu, per_wall = res["instances_per_cpu_s"], res["instances_per_wall_s"]
            print(f"| {trees} | {per_cpu:.3f} | {per_wall:.3f} | {res['mean_reward']:.4f} |")
    print(f"\nCPU seconds of the runs: {sum(d for d in data.get('cpu_s', {}).values()):.0f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-items", type=int, default=20)
    p.add_argument("--side", type=int, default=30)
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--simulations", type=int, default=300, help="baseline simulations per move")
    p.add_argument("--mix", type=float, nargs="+", default=[0.5], help="lambdas of the mix arms")
    p.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS), help="arms to run (default: all)")
    p.add_argument("--lockstep-count", type=int, default=32)
    p.add_argument("--lockstep-simulations", type=int, default=30)
    p.add_argument("--trees", type=int, nargs="+", default=[1, 8, 32])
    p.add_argument("--out", default=str(REPO / "docs" / "results" / "search_levers.json"), help="results, kept per arm")
    p.add_argument("--report", nargs="+", default=None, metavar="JSON", help="only print the tables of these results")
    args = p.parse_args(argv)
    if args.report:
        merged: dict[str, Any] = {"arms": {}, "lockstep": {}, "cpu_s": {}}
        for path in args.report:
            part = json.loads(Path(path).read_text())
            for k in merged:
                merged[k].update(part.get(k, {}))
        report(merged)
        return 0

    from sb3_r2.baselines import SolveOptions

    out_path = Path(args.out)
    data = json.loads(out_path.read_text()) if out_path.exists() else {}
    if data.get("settings", {}).get("instances") != [args.n_items, args.side, args.count, args.seed]:
        data = {"settings": {"instances": [args.n_items, args.side, args.count, args.seed]}, "arms": {}, "lockstep": {}}
    data.setdefault("cpu_s", {})
    inst = make_instances(3, args.n_items, args.count, args.seed, args.side)
    base = SolveOptions(simulations=args.simulations, incumbent=False, rollout_mix=0.0)  # the search before #16
    # untimed: the model file and the compiled kernels (env, ep) load once, before any arm is timed
    run(type(inst)(inst.dim, inst.items[:1], inst.ids[:1]), "r2", replace(base, simulations=2, rollout_mix=0.5))

    def arm(name: str, method: str, opts: Any) -> None:
        if name in data["arms"]:
            print(f"{name}: kept from {out_path}")
            return
        res = {**run(inst, method, opts), "simulations": opts.simulations}
        data["arms"][name] = res
        data["cpu_s"][name] = res["cpu_s"] * args.count
        _save(out_path, data)
        print(f"{name}: {res['mean_reward']:.4f} ± {res['std_reward']:.4f}, {res['cpu_s']:.2f} CPU s "
              f"({res['wall_s']:.2f} wall s) per instance, sources {res['sources']}", flush=True)  # fmt: skip

    if "baseline" in args.arms:
        arm(f"baseline PUCT-{args.simulations}", "r2", base)
    if "incumbent" in args.arms:
        arm(f"incumbent PUCT-{args.simulations}", "r2", replace(base, incumbent=True))
    if {"mix", "mix+incumbent"} & set(args.arms):
        # equal CPU time: the CPU seconds per simulation of the plain search and of each mix, on two instances
        two = type(inst)(inst.dim, inst.items[:2], inst.ids[:2])
        cal = replace(base, simulations=30)
        t_plain = run(two, "r2", cal)["cpu_s"]
        for lam in args.mix:
            t_mix = run(two, "r2", replace(cal, rollout_mix=lam))["cpu_s"]
            sims = max(1, round(args.simulations * t_plain / t_mix))
            print(f"calibration: lambda {lam}: {t_mix / t_plain:.2f}x the CPU per simulation -> {sims} simulations")
            if "mix" in args.arms:
                arm(f"mix lambda={lam} PUCT-{sims}", "r2", replace(base, simulations=sims, rollout_mix=lam))
            if "mix+incumbent" in args.arms:
                both = replace(base, simulations=sims, rollout_mix=lam, incumbent=True)
                arm(f"mix lambda={lam} + incumbent PUCT-{sims}", "r2", both)
    if "ep" in args.arms:
        arm("ep --starts 16 --beam 16", "ep", SolveOptions(starts=16, beam=16))
    if "lockstep" in args.arms:
        lock = make_instances(3, args.n_items, args.lockstep_count, args.seed + 1, args.side)
        for trees in args.trees:
            if str(trees) in data["lockstep"]:
                continue
            opts = SolveOptions(simulations=args.lockstep_simulations, trees=trees, incumbent=False, rollout_mix=0.0)
            res = run(lock, "r2", opts)
            res.update(instances_per_cpu_s=1.0 / res["cpu_s"], instances_per_wall_s=1.0 / res["wall_s"])
            data["lockstep"][str(trees)] = res
            data["cpu_s"][f"lockstep {trees}"] = res["cpu_s"] * args.lockstep_count
            _save(out_path, data)
            print(f"lockstep trees={trees}: {res['instances_per_cpu_s']:.3f} instances per CPU s", flush=True)
    print()
    report(data)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

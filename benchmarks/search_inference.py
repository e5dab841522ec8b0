"""PUCT against Gumbel AlphaZero search at inference, with the shipped models (issue #13, measurement 1).

On ``--count`` generated instances per dimension (the appendix-A generator, side 10, drawn exactly as
``sb3-r2 generate --dim D --n-items 10 --count N --seed S`` draws them), every arm solves one instance at a
time with one tree and one torch thread, through the library's ``r2`` method (the path ``sb3-r2 solve
--method r2`` takes: :func:`sb3_r2.baselines.runner.solve_instances`, every packing checked). Per arm: mean reward, its
std, the share of optimal packings (reward 1), wall seconds and process CPU seconds per instance.

The full measurement (the tables and the figure of docs/search.md)::

    nice -n 5 python benchmarks/search_inference.py           # both dims, 100 instances, the default arms
    python benchmarks/search_inference.py --dims 3 --arms puct:300 gumbel:32 --count 20   # a quick look

Outputs (``--out-dir``, default ``docs/results``; ``--fig-dir``, default ``docs/figures``):
``search_inference.csv`` (one row per arm and settings; rows already there for the same settings are not
run again, so a killed run resumes at the next arm), ``search_inference_{dim}d.md`` (one table per dim) and
``search_inference.png`` (mean reward against seconds per instance, one line per search, one panel per
dim; skipped with a message when matplotlib is missing). The last lines check the issue's target: on 3D,
Gumbel-32 within 0.01 of PUCT-300's mean reward in at most a third of its time.

Gumbel arms need ``SolveOptions(search=..., max_considered_actions=...)``; a version of sb3_r2 without
them reports one line per arm and the script exits with status 1 after running the other arms.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_r2.search.selection import SEARCH_KINDS as SEARCHES

REPO = Path(__file__).resolve().parents[1]
DEFAULT_ARMS = ["puct:16,32,64,300", "gumbel:4,8,16,32,64"]
#: the columns of the CSV; the first ones (up to ``mean_reward``) identify a measurement
COLUMNS = [
    "dim",
    "n_items",
    "side",
    "count",
    "seed",
    "support",
    "model_sha256",
    "search",
    "simulations",
    "max_considered_actions",
    "mean_reward",
    "std_reward",
    "optimal_share",
    "seconds_per_instance",
    "cpu_seconds_per_instance",
]
KEY = COLUMNS[: COLUMNS.index("mean_reward")]


@dataclass(frozen=True)
class Arm:
    """One search setting: ``search`` (``"puct"`` or ``"gumbel"``) with ``simulations`` per move."""

    search: str
    simulations: int

    @property
    def label(self) -> str:
        return f"{'PUCT' if self.search == 'puct' else 'Gumbel'}-{self.simulations}"

    def __str__(self) -> str:
        return f"{self.search}:{self.simulations}"


def parse_arms(specs: list[str]) -> list[Arm]:
    """``["puct:16,32", "gumbel:8"]`` -> the arms, in order, without repeats.

    :raises ValueError: one line, for a spec that is not ``SEARCH:N[,N...]`` with ``N >= 1``.
    """
    arms: list[Arm] = []
    for spec in specs:
        search, sep, counts = spec.partition(":")
        if not sep or search not in SEARCHES or not counts:
            raise ValueError(f"arm {spec!r} is not SEARCH:N[,N...] with SEARCH one of {', '.join(SEARCHES)}")
        for c in counts.split(","):
            if not c.isdigit() or int(c) < 1:
                raise ValueError(f"arm {spec!r}: {c!r} is not a number of simulations >= 1")
            arm = Arm(search, int(c))
            if arm not in arms:
                arms.append(arm)
    return arms


def solve_options(arm: Arm, max_considered_actions: int, **kwargs: Any) -> Any:
    """The :class:`~sb3_r2.baselines.SolveOptions` of ``arm`` (the search named, so a Gumbel-trained model
    still searches with PUCT in a PUCT arm)."""
    from sb3_r2.baselines import SolveOptions

    search = {"search": arm.search, "max_considered_actions": max_considered_actions if arm.search == "gumbel" else None}
    return SolveOptions(simulations=arm.simulations, rollout_mix=0.0, **kwargs, **search)


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return [dict(r) for r in csv.DictReader(f)]


def write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    """``rows`` to ``path`` whole or not at all (:func:`sb3_r2.common.files.atomic_write`)."""
    from sb3_r2.common.files import atomic_write

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(buf.getvalue().encode("utf-8")))


def write_text(path: Path, text: str) -> None:
    from sb3_r2.common.files import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def markdown_table(header: list[str], body: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def make_instances(dim: int, n_items: int, count: int, seed: int, side: int) -> Any:
    """The instances ``sb3-r2 generate --dim DIM --n-items N --count COUNT --seed SEED --side SIDE`` writes."""
    from sb3_r2.envs.generator import generate
    from sb3_r2.envs.instances import InstanceSet

    rng = np.random.default_rng(seed)
    items = [generate(dim, n_items, side, rng) for _ in range(count)]
    return InstanceSet(dim, items, [f"{dim}d-{n_items}-s{seed}-{k}" for k in range(count)])


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_arm(instances: Any, arm: Arm, opts: Any) -> dict[str, float]:
    """Solve every instance with ``arm``, one at a time (one tree, one torch thread)."""
    from sb3_r2.baselines.runner import solve_instances

    solve_instances(type(instances)(instances.dim, instances.items[:1]), "r2", opts)  # untimed: load, compile
    c0 = time.process_time()
    sols = solve_instances(instances, "r2", opts)
    cpu = time.process_time() - c0
    r = np.array([s.reward for s in sols])
    return {
        "mean_reward": float(r.mean()),
        "std_reward": float(r.std()),
        "optimal_share": float(np.mean(r >= 1 - 1e-9)),
        "seconds_per_instance": float(np.mean([s.seconds for s in sols])),
        "cpu_seconds_per_instance": cpu / len(sols),
    }


def _fmt(row: dict[str, Any]) -> dict[str, Any]:
    out = dict(row)
    for k in ("mean_reward", "std_reward", "optimal_share"):
        out[k] = f"{float(row[k]):.4f}"
    for k in ("seconds_per_instance", "cpu_seconds_per_instance"):
        out[k] = f"{float(row[k]):.4g}"
    return out


def dim_table(rows: list[dict[str, Any]], dim: int, count: int) -> str:
    header = ["search", "simulations", "mean reward", "std", "optimal", "s / instance", "CPU s / instance"]
    body = [
        [
            r["search"] + (f" (m={r['max_considered_actions']})" if r["search"] == "gumbel" else ""),
            r["simulations"],
            f"{float(r['mean_reward']):.4f}",
            f"{float(r['std_reward']):.4f}",
            f"{float(r['optimal_share']):.0%}",
            f"{float(r['seconds_per_instance']):.3f}",
            f"{float(r['cpu_seconds_per_instance']):.3f}",
        ]
        for r in sorted(rows, key=lambda r: (SEARCHES.index(r["search"]), int(r["simulations"])))
    ]
    title = f"{dim}D-10, shipped model, {count} instances, one tree and one torch thread per instance\n\n"
    return title + markdown_table(header, body)


def plot(rows_by_dim: dict[int, list[dict[str, Any]]], path: Path) -> str:
    try:
        import matplotlib
    except ModuleNotFoundError:
        return "figure skipped: matplotlib is not installed (pip install 'sb3-r2[plot]')"
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter, LogLocator

    dims = sorted(d for d, rows in rows_by_dim.items() if rows)
    if not dims:
        return "figure skipped: no rows"
    fig, axes = plt.subplots(1, len(dims), figsize=(5.5 * len(dims), 4), squeeze=False)
    for ax, dim in zip(axes[0], dims):
        for search, marker in zip(SEARCHES, "os"):
            rs = sorted((r for r in rows_by_dim[dim] if r["search"] == search), key=lambda r: int(r["simulations"]))
            if not rs:
                continue
            x = [float(r["seconds_per_instance"]) for r in rs]
            y = [float(r["mean_reward"]) for r in rs]
            ax.plot(x, y, marker=marker, label="PUCT" if search == "puct" else "Gumbel")
            for xi, yi, r in zip(x, y, rs):
                ax.annotate(str(r["simulations"]), (xi, yi), textcoords="offset points", xytext=(4, -10), fontsize=8)
        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))  # labelled 1-2-5 ticks: the default's overlap
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(FormatStrFormatter("%g"))
        ax.set_xlabel("seconds per instance (one tree, one thread)")
        ax.set_ylabel("mean reward")
        ax.set_title(f"{dim}D-10, shipped model")
        ax.grid(alpha=0.3)
        ax.legend()
    return save_figure(fig, path)


def save_figure(fig: Any, path: Path) -> str:
    """Write ``fig`` as a PNG at ``path`` atomically and close it; the line to print."""
    import matplotlib.pyplot as plt

    from sb3_r2.common.files import atomic_path

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return f"wrote {path}"


def target_check(rows: list[dict[str, Any]]) -> str:
    """The issue's target on 3D: Gumbel-32 within 0.01 of PUCT-300's mean reward, in at most a third of its time."""
    pick = {(r["search"], int(r["simulations"])): r for r in rows}
    g, p = pick.get(("gumbel", 32)), pick.get(("puct", 300))
    if g is None or p is None:
        missing = " and ".join(name for name, r in (("gumbel:32", g), ("puct:300", p)) if r is None)
        return f"target (3D: Gumbel-32 within 0.01 of PUCT-300, <= 1/3 of its time): cannot check, no {missing} row"
    gr, pr = float(g["mean_reward"]), float(p["mean_reward"])
    gt, pt = float(g["seconds_per_instance"]), float(p["seconds_per_instance"])
    gc, pc = float(g["cpu_seconds_per_instance"]), float(p["cpu_seconds_per_instance"])
    ok = gr >= pr - 0.01 and gt <= pt / 3
    return (
        f"target (3D: Gumbel-32 within 0.01 of PUCT-300's mean reward, <= 1/3 of its time): {'yes' if ok else 'no'}: "
        f"reward {gr:.4f} vs {pr:.4f} (difference {gr - pr:+.4f}), {gt:.3f} vs {pt:.3f} s per instance "
        f"(ratio {gt / pt:.2f}; CPU s {gc:.3f} vs {pc:.3f}, ratio {gc / pc:.2f})"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dims", type=int, nargs="+", choices=(2, 3), default=[2, 3])
    p.add_argument("--arms", nargs="+", default=DEFAULT_ARMS, help="SEARCH:N[,N...] (default: %(default)s)")
    p.add_argument("--count", type=int, default=100, help="instances per dim (default: 100)")
    p.add_argument("--seed", type=int, default=12345, help="generator seed, as sb3-r2 generate --seed (default: 12345)")
    p.add_argument("--n-items", type=int, default=10)
    p.add_argument("--side", type=int, default=10)
    p.add_argument("--max-considered-actions", type=int, default=16, help="Gumbel's m (default: 16)")
    p.add_argument("--model", action="append", default=[], metavar="DIM=PATH", help="a model other than the shipped one")
    p.add_argument("--out-dir", type=Path, default=REPO / "docs" / "results", help="CSV and tables (default: docs/results)")
    p.add_argument("--fig-dir", type=Path, default=REPO / "docs" / "figures", help="the figure (default: docs/figures)")
    p.add_argument("--no-figure", dest="figure", action="store_false")
    args = p.parse_args(argv)
    try:
        arms = parse_arms(args.arms)
        models = {int(d): Path(m) for d, _, m in (s.partition("=") for s in args.model)}
    except ValueError as e:
        p.error(str(e))
    if args.count < 1:
        p.error("--count must be >= 1")
    for path in models.values():
        if not path.is_file():
            p.error(f"model file {path} not found")

    import sb3_r2  # noqa: F401  (registers the envs)
    from sb3_r2.r2zero.inference import default_model_path

    csv_path = args.out_dir / "search_inference.csv"
    rows = read_rows(csv_path)
    current: dict[int, list[dict[str, Any]]] = {}
    for dim in args.dims:
        model = models.get(dim, default_model_path(dim))
        inst = make_instances(dim, args.n_items, args.count, args.seed, args.side)
        settings = {
            "dim": dim,
            "n_items": args.n_items,
            "side": args.side,
            "count": args.count,
            "seed": args.seed,
            "support": True,
            "model_sha256": _sha256(model)[:16],
        }
        current[dim] = []
        for arm in arms:
            m = args.max_considered_actions if arm.search == "gumbel" else ""
            key = {**settings, "search": arm.search, "simulations": arm.simulations, "max_considered_actions": m}
            done = next((r for r in rows if all(str(r[k]) == str(v) for k, v in key.items())), None)
            if done is not None:
                print(f"{dim}D {arm.label}: done before, skipped")
                current[dim].append(done)
                continue
            opts = solve_options(arm, args.max_considered_actions, model=str(model))
            result = run_arm(inst, arm, opts)
            row = {**key, **result}
            rows.append(_fmt(row))
            current[dim].append(_fmt(row))
            write_csv(csv_path, rows, COLUMNS)  # after every arm: a killed run resumes at the next one
            print(
                f"{dim}D {arm.label}: mean reward {result['mean_reward']:.4f} (± {result['std_reward']:.4f}), "
                f"optimal {result['optimal_share']:.0%}, {result['seconds_per_instance']:.3f} s "
                f"({result['cpu_seconds_per_instance']:.3f} CPU s) per instance",
                flush=True,
            )
        if current[dim]:
            table = args.out_dir / f"search_inference_{dim}d.md"
            write_text(table, dim_table(current[dim], dim, args.count))
            print(f"wrote {table}")
    if args.figure:
        print(plot(current, args.fig_dir / "search_inference.png"))
    if 3 in current:
        print(target_check(current[3]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

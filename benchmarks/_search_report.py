"""The report side of ``benchmarks/search_training.py``: the summary table's cells, the issue's target check and the
learning-curve figure (r2-net test reward against training CPU minutes, one line per run).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["MEAN_KEYS", "plot_curves", "target_check"]

MEAN_KEYS = ("cpu_min", "r2_net", "r2")


def _cells(row: dict[str, Any], arm: str, seed: Any, *, bold: bool = False) -> list[Any]:
    b = "**" if bold else ""
    its = f"{row['iterations']:.1f}" if bold else row["iterations"]
    rewards = [f"{b}{row[k]:.4f}{b}" for k in ("r2_net", "r2")]
    return [arm, seed, its, f"{row['games']:.0f}", f"{row['cpu_min']:.1f}", *rewards]


def target_check(means: dict[str, dict[str, float]]) -> str:
    """Gumbel with at most a quarter of PUCT-32's simulations reaches at least PUCT-32's test reward."""
    ref = means.get("PUCT-32")
    few = {k: v for k, v in means.items() if k.startswith("Gumbel-") and int(k.split("-")[1]) <= 32 // 4}
    if ref is None or not few:
        return "target (Gumbel with <= 8 simulations reaches PUCT-32's test reward): cannot check, no PUCT-32 or Gumbel-8 runs"
    lines = []
    for label, mu in few.items():
        verdict = [f"{k} {'yes' if mu[k] >= ref[k] else 'no'} ({mu[k]:.4f} vs {ref[k]:.4f})" for k in ("r2_net", "r2")]
        lines.append(f"target ({label} reaches PUCT-32's test reward at equal CPU, mean over seeds): " + "; ".join(verdict))
    return "\n".join(lines)


def plot_curves(runs: list[dict[str, Any]], path: Path, budget_min: float) -> str:
    try:
        import matplotlib
    except ModuleNotFoundError:
        return "figure skipped: matplotlib is not installed (pip install 'sb3-r2[plot]')"
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from search_inference import save_figure

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    labels = sorted({r["arm"].label for r in runs})
    colours = {label: f"C{i}" for i, label in enumerate(labels)}
    styles = ["-", "--", ":", "-."]
    for r in runs:
        pts = [(s["cpu_s"] / 60, r["eval"]["r2_net"][str(s["iteration"])]["mean"]) for s in r["record"]["snapshots"]]
        x, y = zip(*pts)
        ax.plot(
            x,
            y,
            styles[r["seed"] % len(styles)],
            color=colours[r["arm"].label],
            marker=".",
            label=f"{r['arm'].label}, seed {r['seed']}",
        )
    ax.set_xlabel("training CPU minutes")
    ax.set_ylabel("r2-net test reward (network alone)")
    ax.set_xlim(0, max(budget_min, *(s["cpu_s"] / 60 for r in runs for s in r["record"]["snapshots"])) * 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)

"""The ablation's figures: fig. 2 (learning curves, one seed or several) and fig. 3 (reward proportions)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from sb3_r2.experiments.ablation.recorder import _BIN_KEYS, REWARD_BINS
from sb3_r2.experiments.ablation.summary import _aligned

__all__ = ["plot_learning_curves", "plot_learning_curves_seeds", "plot_reward_proportions"]


#: line colours of fig. 2 (the paper: 50 blue, 75 green, 90 purple, Rank-Free red)
_COLOURS = {None: "tab:red", 50.0: "tab:blue", 75.0: "tab:green", 90.0: "tab:purple"}


def plot_learning_curves_seeds(
    runs: dict[int, dict[str, list[dict[str, Any]]]], path: str | os.PathLike, band: str = "minmax"
) -> None:
    """Fig. 2 over seeds: per setting the seed-mean mean reward and optimality % per iteration, with a band.

    :param runs: ``{seed: {label: rows}}``.
    :param path: the PNG.
    :param band: ``"minmax"`` (min to max over seeds) or ``"std"`` (mean ± sample std over seeds).
    :raises ValueError: another ``band``, or seeds that do not line up.
    """
    if band not in ("minmax", "std"):
        raise ValueError(f"band must be 'minmax' or 'std', got {band!r}")
    aligned = _aligned(runs)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, (ax_r, ax_o) = plt.subplots(1, 2, figsize=(11, 4))
    for k, (label, per) in enumerate(aligned.items()):
        it = [r["iteration"] for r in per[0]]
        c = _colour(per[0], k)
        for ax, key, scale in ((ax_r, "mean_reward", 1.0), (ax_o, "optimality", 100.0)):
            v = scale * np.array([[r[key] for r in rows] for rows in per], dtype=np.float64)
            mean = v.mean(axis=0)
            if band == "minmax":
                lo, hi = v.min(axis=0), v.max(axis=0)
            else:
                sd = v.std(axis=0, ddof=1) if len(v) > 1 else np.zeros_like(mean)
                lo, hi = mean - sd, mean + sd
            ax.plot(it, mean, color=c, label=label)
            ax.fill_between(it, lo, hi, color=c, alpha=0.15, linewidth=0)
    n = len(runs)
    what = f"{n} seeds, " + ("min-max" if band == "minmax" else "±1 std") if n > 1 else "1 seed"
    ax_r.set(xlabel="iteration", ylabel="mean reward", title=f"Mean reward of self-play games ({what})")
    ax_o.set(xlabel="iteration", ylabel="optimality (%)", title=f"Games with reward 1 ({what})", ylim=(-2, 102))
    for ax in (ax_r, ax_o):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _colour(rows: list[dict[str, Any]], k: int):
    pct = rows[0]["percentile"] if rows else None
    return _COLOURS.get(pct, f"C{k}")


def plot_learning_curves(results: dict[str, list[dict[str, Any]]], path: str | os.PathLike) -> None:
    """Fig. 2: mean reward and optimality % of the self-play games per iteration, one line per setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, (ax_r, ax_o) = plt.subplots(1, 2, figsize=(11, 4))
    for k, (label, rows) in enumerate(results.items()):
        it = [r["iteration"] for r in rows]
        c = _colour(rows, k)
        ax_r.plot(it, [r["mean_reward"] for r in rows], color=c, label=label)
        ax_o.plot(it, [100 * r["optimality"] for r in rows], color=c, label=label)
    ax_r.set(xlabel="iteration", ylabel="mean reward", title="Mean reward of self-play games")
    ax_o.set(xlabel="iteration", ylabel="optimality (%)", title="Games with reward 1", ylim=(-2, 102))
    for ax in (ax_r, ax_o):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_reward_proportions(
    results: dict[str, list[dict[str, Any]]], path: str | os.PathLike, title: str | None = None
) -> None:
    """Fig. 3: per setting, a stacked bar per iteration of the share of games in each reward bin.

    :param results: ``{label: rows}`` with the ``share_*`` columns.
    :param path: the PNG.
    :param title: a title over the panels (none by default).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    n = len(results)
    cols = 2 if n > 1 else 1
    nrows = (n + cols - 1) // cols
    fig, axes = plt.subplots(nrows, cols, figsize=(6 * cols, 3.5 * nrows), squeeze=False)
    cmap = plt.get_cmap("RdYlBu")
    colours = [cmap(1.0 - k / (len(REWARD_BINS) - 1) * 0.95) for k in range(len(REWARD_BINS))]  # dark blue .. red
    for ax, (label, rows) in zip(axes.flat, results.items()):
        it = np.array([r["iteration"] for r in rows])
        bottom = np.zeros(len(rows))
        for (bin_label, _, _), key, c in zip(REWARD_BINS, _BIN_KEYS, colours):
            share = np.array([r[key] for r in rows])
            ax.bar(it, share, bottom=bottom, width=1.0, color=c, label=bin_label, linewidth=0)
            bottom += share
        ax.set(title=label, xlabel="iteration", ylabel="share of games", ylim=(0, 1))
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", title="reward")
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 0.88, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)

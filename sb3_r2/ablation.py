"""Threshold ablation of the R2 paper (sec. 5.1 and 6.2, fig. 2-3): R2Zero on 2D bin packing with 10 items,
trained once per ranking percentile ``alpha`` (50, 75, 90) and once Rank-Free (the raw MDP reward as the
value target).

``sb3-r2 ablation --out DIR`` trains one R2Zero per setting from the same seed and records, per iteration,
the raw MDP rewards of the games self-play played (:class:`GameRewardRecorder`). Under ``DIR`` it writes:

- ``curves_{label}.csv`` per setting (written when the setting finishes; a finished setting is not
  recomputed, so an interrupted run resumes with the next setting) and ``curves.csv``, all settings;
- ``learning_curves.png`` (fig. 2): mean reward and optimality % per iteration, one line per setting;
- ``reward_proportions.png`` (fig. 3): per setting, a stacked bar per iteration of the share of games in
  the reward bins :data:`REWARD_BINS` (dark blue: reward 1, red: the lowest bin);
- ``settings.json``: the run's settings (a rerun with other settings into the same folder is refused).

``--quick`` runs a tiny version (seconds) to check the pipeline; its curves mean nothing.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_r2.common.argtypes import percentile_or_none, positive_int

__all__ = [
    "REWARD_BINS",
    "GameRewardRecorder",
    "add_arguments",
    "parse_percentile",
    "plot_learning_curves",
    "plot_reward_proportions",
    "read_curves",
    "run",
    "run_ablation",
    "setting_label",
]

#: Reward bins of fig. 3 as ``(label, low, high)``: ``low <= r < high``; the first bin is the optimum ``r = 1``.
REWARD_BINS: tuple[tuple[str, float, float], ...] = (
    ("1.0", 1.0 - 1e-9, np.inf),
    ("[0.95,1)", 0.95, 1.0 - 1e-9),
    ("[0.9,0.95)", 0.9, 0.95),
    ("[0.85,0.9)", 0.85, 0.9),
    ("[0.8,0.85)", 0.8, 0.85),
    ("<0.8", -np.inf, 0.8),
)
_BIN_KEYS = [f"share_{label}" for label, _, _ in REWARD_BINS]
_COLUMNS = [
    "setting",
    "percentile",
    "iteration",
    "timesteps",
    "games",
    "mean_reward",
    "std_reward",
    "optimality",
    "win_rate",
    "threshold",
    "seconds",
    *_BIN_KEYS,
]
#: Quick pipeline check: 2 iterations of 4 games, 4 simulations per move, 5 gradient steps.
QUICK = dict(total_timesteps=80, n_simulations=4, episodes_per_iteration=4, gradient_steps=5, batch_size=16)
#: line colours of fig. 2 (the paper: 50 blue, 75 green, 90 purple, Rank-Free red)
_COLOURS = {None: "tab:red", 50.0: "tab:blue", 75.0: "tab:green", 90.0: "tab:purple"}


def parse_percentile(text: str | float | None) -> float | None:
    """``"none"`` (also ``"free"``, ``"rank-free"``, ``None``) for Rank-Free, else a percentile in (0, 100).

    :raises ValueError: anything else.
    """
    if text is None or (isinstance(text, str) and text.strip().lower() in ("none", "free", "rank-free")):
        return None
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"a percentile must be a number in (0, 100) or 'none', got {text!r}") from None
    if isinstance(text, bool) or not 0 < v < 100:
        raise ValueError(f"a percentile must be a number in (0, 100) or 'none', got {text!r}")
    return v


def setting_label(percentile: float | None) -> str:
    """``"rank-free"`` or ``"rank-75"`` (``"rank-62.5"`` for non-integers)."""
    if percentile is None:
        return "rank-free"
    return f"rank-{percentile:g}"


def reward_shares(rewards: Sequence[float]) -> list[float]:
    """Share of ``rewards`` in each of :data:`REWARD_BINS` (sums to 1; zeros for no rewards)."""
    r = np.asarray(rewards, dtype=np.float64)
    if len(r) == 0:
        return [0.0] * len(REWARD_BINS)
    return [float(np.mean((r >= lo) & (r < hi))) for _, lo, hi in REWARD_BINS]


class GameRewardRecorder(BaseCallback):
    """Per iteration of :class:`~sb3_r2.r2zero.R2Zero`, the raw MDP rewards of the games self-play finished.

    An iteration is one ``on_rollout_start``/``on_rollout_end`` pair (the ``episodes_per_iteration``
    games); a game's reward is ``info["episode"]["r"]`` at its last move. :attr:`rows` gets one dict per
    iteration: ``iteration``, ``timesteps``, ``games``, ``mean_reward``, ``std_reward``, ``optimality``
    (share of games with reward 1, sec. 5.1), ``win_rate`` and ``threshold`` (the ranked-reward buffer's),
    ``seconds`` and the :data:`REWARD_BINS` shares; :attr:`rewards` keeps the raw rewards per iteration.

    :param verbose: 1 prints one line per iteration.
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.rows: list[dict[str, Any]] = []
        self.rewards: list[list[float]] = []
        self._current: list[float] = []
        self._t0 = 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()

    def _on_rollout_start(self) -> None:
        self._current = []

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done and "episode" in info:
                self._current.append(float(info["episode"]["r"]))
        return True

    def _on_rollout_end(self) -> None:
        r = np.asarray(self._current, dtype=np.float64)
        self.rewards.append(r.tolist())
        row: dict[str, Any] = {
            "iteration": len(self.rows) + 1,
            "timesteps": int(self.num_timesteps),
            "games": len(r),
            "mean_reward": float(r.mean()) if len(r) else float("nan"),
            "std_reward": float(r.std()) if len(r) else float("nan"),
            "optimality": float(np.mean(r >= 1.0 - 1e-9)) if len(r) else float("nan"),
            "win_rate": float(getattr(self.model, "_last_win_rate", float("nan"))),
            "threshold": float(getattr(self.model, "_last_threshold", float("nan"))),
            "seconds": time.perf_counter() - self._t0,
        }
        row.update(zip(_BIN_KEYS, reward_shares(r)))
        self.rows.append(row)
        if self.verbose:
            print(
                f"  iter {row['iteration']:3d}  moves {row['timesteps']:7d}  mean reward {row['mean_reward']:.4f}  "
                f"optimal {100 * row['optimality']:5.1f}%  threshold {row['threshold']:.4f}  {row['seconds']:.0f} s",
                flush=True,
            )


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_COLUMNS)
        w.writeheader()
        for row in rows:
            w.writerow({k: "none" if k == "percentile" and row.get(k) is None else row.get(k, "") for k in _COLUMNS})
    os.replace(tmp, path)  # a setting's CSV exists only once the setting has finished


def read_curves(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a ``curves*.csv`` with numbers parsed (``percentile`` ``None`` for Rank-Free)."""
    rows = []
    with open(path, newline="") as f:
        for raw in csv.DictReader(f):
            row: dict[str, Any] = {"setting": raw["setting"], "percentile": parse_percentile(raw["percentile"] or "none")}
            for k in _COLUMNS[2:]:
                v = float(raw[k]) if raw.get(k, "") != "" else float("nan")
                row[k] = int(v) if k in ("iteration", "timesteps", "games") else v
            rows.append(row)
    return rows


def _checkpositive_int(value: Any, name: str, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def run_ablation(
    out_dir: str | os.PathLike,
    *,
    percentiles: Sequence[float | str | None] = (None, 50, 75, 90),
    total_timesteps: int = 20_000,
    n_simulations: int = 32,
    episodes_per_iteration: int = 50,
    seed: int = 0,
    dim: int = 2,
    n_items: int = 10,
    reward_buffer_size: int = 250,
    replay_games: int = 500,
    batch_size: int = 32,
    gradient_steps: int = 50,
    learning_rate: float = 1e-3,
    figures: bool = True,
    verbose: int = 1,
) -> dict[str, list[dict[str, Any]]]:
    """Train R2Zero once per percentile (sec. 5.1) and write the curves and fig. 2-3 under ``out_dir``.

    Every setting starts from the same seed (same network initialisation and instance stream) and differs
    only in ``percentile``; the other parameters are those of :class:`~sb3_r2.r2zero.R2Zero` (defaults:
    sec. 5, except ``n_simulations``, 300 in the paper, and the budget).

    :param out_dir: output folder (created).
    :param percentiles: settings; ``None`` or ``"none"`` is Rank-Free.
    :param total_timesteps: moves per setting (whole iterations of ``episodes_per_iteration * n_items``).
    :param n_simulations: MCTS simulations per move.
    :param episodes_per_iteration: games per iteration (sec. 5: 50).
    :param seed: seed of every setting.
    :param dim: 2 (the paper's fig. 3) or 3.
    :param n_items: items per instance (the paper: 10).
    :param reward_buffer_size: ranked-reward buffer (sec. 5: 250).
    :param replay_games: games in the replay ``D`` (sec. 5: 500).
    :param batch_size: mini-batch size (sec. 5: 32).
    :param gradient_steps: Adam steps per iteration (sec. 5: 50).
    :param learning_rate: Adam learning rate.
    :param figures: write the two PNGs (needs matplotlib).
    :param verbose: 1 prints progress.
    :return: ``{label: rows}`` per setting, in the order given.
    :raises ValueError: bad arguments, or ``out_dir`` holds a run with other settings.
    """
    import gymnasium as gym

    from sb3_r2.r2zero import R2Zero

    pcts = [parse_percentile(p) for p in percentiles]
    if not pcts:
        raise ValueError("percentiles must name at least one setting")
    if len(set(pcts)) != len(pcts):
        raise ValueError(f"percentiles must be distinct, got {list(percentiles)!r}")
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    settings = {
        "total_timesteps": _checkpositive_int(total_timesteps, "total_timesteps"),
        "n_simulations": _checkpositive_int(n_simulations, "n_simulations"),
        "episodes_per_iteration": _checkpositive_int(episodes_per_iteration, "episodes_per_iteration"),
        "seed": _checkpositive_int(seed, "seed", 0),
        "dim": dim,
        "n_items": _checkpositive_int(n_items, "n_items"),
        "reward_buffer_size": _checkpositive_int(reward_buffer_size, "reward_buffer_size"),
        "replay_games": _checkpositive_int(replay_games, "replay_games"),
        "batch_size": _checkpositive_int(batch_size, "batch_size"),
        "gradient_steps": _checkpositive_int(gradient_steps, "gradient_steps", 0),
        "learning_rate": float(learning_rate),
    }
    if not settings["learning_rate"] > 0:
        raise ValueError(f"learning_rate must be positive, got {learning_rate!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings_path = out / "settings.json"
    if settings_path.exists():
        old = json.loads(settings_path.read_text())
        if old != settings:
            diff = {k: (old.get(k), v) for k, v in settings.items() if old.get(k) != v}
            raise ValueError(f"{out} holds an ablation with other settings {diff} (old, new); use another --out")
    else:
        settings_path.write_text(json.dumps(settings, indent=2) + "\n")

    results: dict[str, list[dict[str, Any]]] = {}
    for pct in pcts:
        label = setting_label(pct)
        path = out / f"curves_{label}.csv"
        if path.exists():
            if verbose:
                print(f"{label}: done already ({path})", flush=True)
            results[label] = read_curves(path)
            continue
        if verbose:
            print(f"{label}: training {settings['total_timesteps']} moves", flush=True)
        env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=settings["n_items"])
        model = R2Zero(
            "SetPolicy",
            env,
            learning_rate=settings["learning_rate"],
            episodes_per_iteration=settings["episodes_per_iteration"],
            reward_buffer_size=settings["reward_buffer_size"],
            percentile=pct,
            n_simulations=settings["n_simulations"],
            replay_games=settings["replay_games"],
            batch_size=settings["batch_size"],
            gradient_steps=settings["gradient_steps"],
            n_parallel_games=min(50, settings["episodes_per_iteration"]),
            seed=settings["seed"],
            device="cpu",
        )
        recorder = GameRewardRecorder(verbose=verbose)
        model.learn(settings["total_timesteps"], callback=recorder, log_interval=0)
        env.close()
        rows = [{"setting": label, "percentile": "none" if pct is None else pct, **row} for row in recorder.rows]
        _write_csv(path, rows)
        results[label] = read_curves(path)
    _write_csv(out / "curves.csv", [row for rows in results.values() for row in rows])
    if figures:
        plot_learning_curves(results, out / "learning_curves.png")
        plot_reward_proportions(results, out / "reward_proportions.png")
    return results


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


def plot_reward_proportions(results: dict[str, list[dict[str, Any]]], path: str | os.PathLike) -> None:
    """Fig. 3: per setting, a stacked bar per iteration of the share of games in each reward bin."""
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
    fig.tight_layout(rect=(0, 0, 0.88, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------- command line
def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``sb3-r2 ablation``."""
    p.add_argument("--out", default="ablation-results", help="output folder (default: ablation-results)")
    p.add_argument("--total-timesteps", type=positive_int, default=20_000, help="moves per setting (default: 20000)")
    p.add_argument("--simulations", type=positive_int, default=32, help="MCTS simulations per move (default: 32)")
    p.add_argument("--episodes-per-iteration", type=positive_int, default=50, help="games per iteration (default: 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of every setting (default: 0)")
    p.add_argument(
        "--percentiles",
        type=percentile_or_none,
        nargs="+",
        default=[None, 50.0, 75.0, 90.0],
        metavar="P",
        help="percentiles alpha, 'none' for Rank-Free (default: none 50 75 90)",
    )
    p.add_argument("--dim", type=int, choices=(2, 3), default=2, help="2D (the paper's fig. 3) or 3D (default: 2)")
    p.add_argument("--n-items", type=positive_int, default=10, help="items per instance (default: 10)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")
    p.add_argument("--no-figures", action="store_true", help="write the CSVs only")
    p.add_argument("--quick", action="store_true", help="tiny pipeline check (seconds): overrides the budget flags")


def run(args: argparse.Namespace) -> int:
    """``sb3-r2 ablation``: run or resume the ablation and print where the results are."""
    import torch as th

    th.set_num_threads(args.threads)
    kwargs: dict[str, Any] = dict(
        total_timesteps=args.total_timesteps,
        n_simulations=args.simulations,
        episodes_per_iteration=args.episodes_per_iteration,
    )
    if args.quick:
        kwargs.update(QUICK)
    t0 = time.perf_counter()
    results = run_ablation(
        args.out,
        percentiles=args.percentiles,
        seed=args.seed,
        dim=args.dim,
        n_items=args.n_items,
        figures=not args.no_figures,
        **kwargs,
    )
    for label, rows in results.items():
        if rows:
            last = rows[-1]
            print(
                f"{label:>10}: {len(rows)} iterations, last mean reward {last['mean_reward']:.4f}, "
                f"optimal {100 * last['optimality']:.0f}%"
            )
    print(f"wrote {args.out}/curves.csv and figures in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0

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

``--seeds S [S ...]`` (:func:`run_ablation_seeds`) runs that once per seed into ``DIR/seed_{S}/`` (each a
folder as above, with the same resume rules) and then writes the aggregate over the seeds: ``summary.md``
and ``summary.csv`` (per setting and 10-iteration block, mean and std over seeds of the block means) and
``learning_curves.png`` / ``reward_proportions.png`` (seed mean, min-max band over seeds).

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

from sb3_r2.common.argtypes import non_negative_int, percentile_or_none, positive_int

__all__ = [
    "REWARD_BINS",
    "GameRewardRecorder",
    "add_arguments",
    "parse_percentile",
    "plot_learning_curves",
    "plot_learning_curves_seeds",
    "plot_reward_proportions",
    "read_curves",
    "read_summary",
    "run",
    "run_ablation",
    "run_ablation_seeds",
    "seed_folder",
    "setting_label",
    "summarize_seeds",
    "summary_markdown",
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


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str] | None = None) -> None:
    """``rows`` as CSV with ``columns`` (default: the curves' :data:`_COLUMNS`); Rank-Free's percentile as ``none``."""
    columns = _COLUMNS if columns is None else columns
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for row in rows:
            w.writerow({k: "none" if k == "percentile" and row.get(k) is None else row.get(k, "") for k in columns})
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


def _non_empty_distinct(parsed: list, given: Sequence, name: str, what: str) -> list:
    """``parsed`` (the values of ``given``), refused when empty or with a repeat."""
    if not parsed:
        raise ValueError(f"{name} must name at least one {what}")
    if len(set(parsed)) != len(parsed):
        raise ValueError(f"{name} must be distinct, got {list(given)!r}")
    return parsed


def _check_percentiles(percentiles: Sequence[float | str | None]) -> list[float | None]:
    return _non_empty_distinct([parse_percentile(p) for p in percentiles], percentiles, "percentiles", "setting")


def _settings(
    *,
    total_timesteps: int,
    n_simulations: int,
    episodes_per_iteration: int,
    seed: int,
    dim: int,
    n_items: int,
    reward_buffer_size: int,
    replay_games: int,
    batch_size: int,
    gradient_steps: int,
    learning_rate: float,
) -> dict[str, Any]:
    """The validated ``settings.json`` of one run (one seed)."""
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
    return settings


def _check_folder(out: Path, settings: dict[str, Any]) -> None:
    """Refuse ``out`` if its ``settings.json`` differs from ``settings``."""
    settings_path = out / "settings.json"
    if settings_path.exists():
        old = json.loads(settings_path.read_text())
        if old != settings:
            keys = list(settings) + [k for k in old if k not in settings]
            diff = {k: (old.get(k), settings.get(k)) for k in keys if old.get(k) != settings.get(k)}
            raise ValueError(f"{out} holds an ablation with other settings {diff} (old, new); use another --out")


def _claim_folder(out: Path, settings: dict[str, Any]) -> None:
    _check_folder(out, settings)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "settings.json").exists():
        (out / "settings.json").write_text(json.dumps(settings, indent=2, allow_nan=False) + "\n")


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

    pcts = _check_percentiles(percentiles)
    settings = _settings(
        total_timesteps=total_timesteps,
        n_simulations=n_simulations,
        episodes_per_iteration=episodes_per_iteration,
        seed=seed,
        dim=dim,
        n_items=n_items,
        reward_buffer_size=reward_buffer_size,
        replay_games=replay_games,
        batch_size=batch_size,
        gradient_steps=gradient_steps,
        learning_rate=learning_rate,
    )
    out = Path(out_dir)
    _claim_folder(out, settings)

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
            n_threads=None,  # sb3-r2 ablation --threads set torch's count: keep it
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


def seed_folder(out_dir: str | os.PathLike, seed: int) -> Path:
    """``out_dir/seed_{seed}``: where :func:`run_ablation_seeds` puts the run of one seed."""
    return Path(out_dir) / f"seed_{seed}"


def _check_seeds(seeds: Sequence[int]) -> list[int]:
    if isinstance(seeds, (str, bytes, int, np.integer)) or not isinstance(seeds, Sequence):
        raise ValueError(f"seeds must be a sequence of integers >= 0, got {seeds!r}")
    return _non_empty_distinct([_checkpositive_int(s, "each seed", 0) for s in seeds], seeds, "seeds", "seed")


def run_ablation_seeds(
    out_dir: str | os.PathLike,
    *,
    seeds: Sequence[int] = (0, 1, 2),
    percentiles: Sequence[float | str | None] = (None, 50, 75, 90),
    block: int = 10,
    figures: bool = True,
    verbose: int = 1,
    **kwargs: Any,
) -> tuple[dict[int, dict[str, list[dict[str, Any]]]], list[dict[str, Any]]]:
    """:func:`run_ablation` once per seed, into ``out_dir/seed_{S}/``, then the aggregate over the seeds.

    Each ``seed_{S}`` folder is exactly a single-seed :func:`run_ablation` folder (same files, same
    ``settings.json`` with ``"seed": S``, same resume rules: a finished seed/setting is read, never
    recomputed), so a single-seed run can be copied in as ``seed_{S}``. Every folder's settings are checked
    before anything is trained. Under ``out_dir`` it writes:

    - ``settings.json``: the shared settings (those of a seed folder without ``seed``; a rerun with other
      settings is refused, a rerun with more seeds is not);
    - ``summary.csv`` and ``summary.md``: per setting and block of ``block`` iterations, the mean over
      seeds and the sample standard deviation over seeds (``n - 1``; ``nan`` for one seed) of each seed's
      block mean reward, optimality and reward-bin shares (:func:`summarize_seeds`);
    - ``learning_curves.png`` (seed mean, min-max band over seeds; :func:`plot_learning_curves_seeds`) and
      ``reward_proportions.png`` (shares averaged over seeds).

    :param out_dir: output folder (created).
    :param seeds: seeds, distinct integers >= 0; each one is the ``seed`` of a :func:`run_ablation`.
    :param percentiles: settings; ``None`` or ``"none"`` is Rank-Free.
    :param block: iterations per block of the summary (the last block may be shorter).
    :param figures: write the PNGs, per seed and aggregate (needs matplotlib).
    :param verbose: 1 prints progress.
    :param kwargs: the other parameters of :func:`run_ablation` (``total_timesteps``, ``n_simulations``,
        ``episodes_per_iteration``, ``dim``, ``n_items``, ...), the same for every seed.
    :return: ``({seed: {label: rows}}, summary rows)``.
    :raises ValueError: bad arguments, or a folder holds a run with other settings.
    """
    if "seed" in kwargs:
        raise ValueError("run_ablation_seeds takes seeds=[...], not seed=")
    seed_list = _check_seeds(seeds)
    _check_percentiles(percentiles)
    block = _checkpositive_int(block, "block")
    per_seed = {s: _settings(seed=s, **_with_defaults(kwargs)) for s in seed_list}
    root = Path(out_dir)
    shared = {k: v for k, v in per_seed[seed_list[0]].items() if k != "seed"}
    shared["layout"] = "seed_{seed}"
    root_settings = root / "settings.json"
    if root_settings.exists() and "seed" in json.loads(root_settings.read_text()):
        raise ValueError(f"{root} holds a single-seed ablation (--seed); use another --out, or move it to {root}/seed_S")
    _check_folder(root, shared)
    for s in seed_list:
        _check_folder(seed_folder(root, s), per_seed[s])
    _claim_folder(root, shared)

    runs: dict[int, dict[str, list[dict[str, Any]]]] = {}
    for s in seed_list:
        if verbose:
            print(f"seed {s} -> {seed_folder(root, s)}", flush=True)
        runs[s] = run_ablation(seed_folder(root, s), percentiles=percentiles, figures=figures, verbose=verbose, **per_seed[s])
    summary = summarize_seeds(runs, block=block)
    _write_csv(root / "summary.csv", summary, _SUMMARY_COLUMNS)
    (root / "summary.md").write_text(summary_markdown(runs, summary, shared))
    if figures:
        plot_learning_curves_seeds(runs, root / "learning_curves.png")
        n = len(runs)
        plot_reward_proportions(
            _mean_shares(runs),
            root / "reward_proportions.png",
            title=f"Share of games per reward bin, mean over {n} seeds" if n > 1 else "Share of games per reward bin, 1 seed",
        )
    return runs, summary


def _with_defaults(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` of :func:`run_ablation` completed with its defaults (minus the non-settings)."""
    import inspect

    params = inspect.signature(run_ablation).parameters
    unknown = set(kwargs) - set(params)
    if unknown:
        raise ValueError(f"unknown parameters {sorted(unknown)}")
    skip = {"out_dir", "percentiles", "figures", "verbose", "seed"}
    return {k: kwargs.get(k, prm.default) for k, prm in params.items() if k not in skip}


_SUMMARY_METRICS = ["mean_reward", "optimality", *_BIN_KEYS]


def _aligned(runs: dict[int, dict[str, list[dict[str, Any]]]]) -> dict[str, list[list[dict[str, Any]]]]:
    """``{label: [rows of each seed]}``; every seed must have every label with the same iterations."""
    if not runs:
        raise ValueError("no seeds to aggregate")
    seeds = list(runs)
    labels = list(runs[seeds[0]])
    out: dict[str, list[list[dict[str, Any]]]] = {}
    for label in labels:
        per = []
        for s in seeds:
            if label not in runs[s]:
                raise ValueError(f"seed {s} has no setting {label!r}")
            per.append(runs[s][label])
        its = [[r["iteration"] for r in rows] for rows in per]
        for s, it in zip(seeds, its):
            if it != its[0]:
                raise ValueError(
                    f"{label}: seed {s} has iterations {it[:1]}..{it[-1:]} ({len(it)}), "
                    f"seed {seeds[0]} has {len(its[0])}; cannot aggregate"
                )
        out[label] = per
    return out


def _block_mean(rows: list[dict[str, Any]], key: str) -> float:
    """Mean of ``key`` over the games of ``rows`` (iterations weighted by their number of games)."""
    w = np.array([r["games"] for r in rows], dtype=np.float64)
    v = np.array([r[key] for r in rows], dtype=np.float64)
    keep = w > 0
    return float(np.sum(w[keep] * v[keep]) / np.sum(w[keep])) if keep.any() else float("nan")


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else float("nan")


def summarize_seeds(runs: dict[int, dict[str, list[dict[str, Any]]]], block: int = 10) -> list[dict[str, Any]]:
    """Per setting and block of ``block`` iterations, the spread over seeds of each seed's block means.

    For each seed, the block's mean reward, optimality and :data:`REWARD_BINS` shares are the means over
    the block's games (iterations weighted by their games). A row has ``setting``, ``percentile``,
    ``block`` (1-based), ``first_iteration``, ``last_iteration``, ``seeds`` (space-separated), ``n_seeds``,
    ``{metric}_mean`` (over seeds) and ``{metric}_std`` (sample std over seeds, ``nan`` for one seed) for
    ``mean_reward``, ``optimality`` and every ``share_*``, and ``mean_reward_per_seed`` and
    ``optimality_per_seed`` (the seeds' values, space-separated, in the order of ``seeds``).

    :param runs: ``{seed: {label: rows}}`` as :func:`run_ablation_seeds` returns (or :func:`read_curves`
        per file); every seed must have the same settings and iterations.
    :param block: iterations per block (the last block may be shorter).
    :return: the rows, setting by setting, block by block.
    :raises ValueError: seeds that do not line up, or ``block`` < 1.
    """
    block = _checkpositive_int(block, "block")
    seeds = list(runs)
    summary = []
    for label, per in _aligned(runs).items():
        n_iter = len(per[0])
        for b, start in enumerate(range(0, n_iter, block)):
            chunks = [rows[start : start + block] for rows in per]
            row: dict[str, Any] = {
                "setting": label,
                "percentile": per[0][0]["percentile"] if n_iter else None,
                "block": b + 1,
                "first_iteration": chunks[0][0]["iteration"],
                "last_iteration": chunks[0][-1]["iteration"],
                "seeds": " ".join(str(s) for s in seeds),
                "n_seeds": len(seeds),
            }
            for key in _SUMMARY_METRICS:
                values = [_block_mean(c, key) for c in chunks]
                row[f"{key}_mean"], row[f"{key}_std"] = _mean_std(values)
                if key in ("mean_reward", "optimality"):
                    row[f"{key}_per_seed"] = " ".join(repr(v) for v in values)
            summary.append(row)
    return summary


_SUMMARY_COLUMNS = ["setting", "percentile", "block", "first_iteration", "last_iteration", "seeds", "n_seeds"]
_SUMMARY_COLUMNS += [f"{k}_{stat}" for k in _SUMMARY_METRICS for stat in ("mean", "std")]
_SUMMARY_COLUMNS += ["mean_reward_per_seed", "optimality_per_seed"]


def read_summary(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a ``summary.csv`` (:func:`summarize_seeds`'s rows, numbers parsed, ``*_per_seed`` kept as text)."""
    rows = []
    with open(path, newline="") as f:
        for raw in csv.DictReader(f):
            row: dict[str, Any] = {"setting": raw["setting"], "percentile": parse_percentile(raw["percentile"] or "none")}
            for k in _SUMMARY_COLUMNS[2:]:
                if k in ("block", "first_iteration", "last_iteration", "n_seeds"):
                    row[k] = int(raw[k])
                elif k == "seeds" or k.endswith("_per_seed"):
                    row[k] = raw[k]
                else:
                    row[k] = float(raw[k])
            rows.append(row)
    return rows


def _pm(mean: float, std: float, scale: float = 1.0, digits: int = 3) -> str:
    if np.isnan(std):
        return f"{scale * mean:.{digits}f}"
    return f"{scale * mean:.{digits}f} ± {scale * std:.{digits}f}"


def summary_markdown(
    runs: dict[int, dict[str, list[dict[str, Any]]]], summary: list[dict[str, Any]], settings: dict[str, Any]
) -> str:
    """``summary.md``: the tables of :func:`summarize_seeds` (mean ± std over seeds) and per-seed details."""
    seeds = list(runs)
    if not summary:
        return f"# Threshold ablation over seeds {', '.join(map(str, seeds))}\n\nNo iterations recorded.\n"
    labels = list(dict.fromkeys(r["setting"] for r in summary))
    blocks = sorted({(r["block"], r["first_iteration"], r["last_iteration"]) for r in summary})
    by = {(r["setting"], r["block"]): r for r in summary}
    head = "| iterations | " + " | ".join(labels) + " |\n|---|" + "---|" * len(labels) + "\n"
    spread = "then mean ± sample std over seeds (n - 1) of these block means" if len(seeds) > 1 else "one seed, no spread"
    lines = [
        f"# Threshold ablation over seeds {', '.join(map(str, seeds))}\n",
        f"Settings: `{json.dumps(settings)}`.\n",
        f"Per seed, the mean over a block's games (block = up to {blocks[0][2] - blocks[0][1] + 1} iterations); {spread}.\n",
        "## Mean reward of the self-play games\n",
        head
        + "".join(
            f"| {f}-{t} | "
            + " | ".join(_pm(by[lb, b]["mean_reward_mean"], by[lb, b]["mean_reward_std"]) for lb in labels)
            + " |\n"
            for b, f, t in blocks
        ),
        "## Optimality (% of self-play games with reward 1)\n",
        head
        + "".join(
            f"| {f}-{t} | "
            + " | ".join(_pm(by[lb, b]["optimality_mean"], by[lb, b]["optimality_std"], 100, 1) for lb in labels)
            + " |\n"
            for b, f, t in blocks
        ),
    ]
    last_b, f, t = blocks[-1]
    bins = [b[0] for b in REWARD_BINS]
    lines.append(f"## Reward proportions of the last block (iterations {f}-{t}), % of games per bin\n")
    lines.append(
        "| setting | "
        + " | ".join(bins)
        + " |\n|---|"
        + "---|" * len(bins)
        + "\n"
        + "".join(
            f"| {lb} | "
            + " | ".join(_pm(by[lb, last_b][f"{k}_mean"], by[lb, last_b][f"{k}_std"], 100, 1) for k in _BIN_KEYS)
            + " |\n"
            for lb in labels
        )
    )
    lines.append(f"## Per seed, last block (iterations {f}-{t}): mean reward / optimality %\n")
    lines.append(
        "| setting | "
        + " | ".join(f"seed {s}" for s in seeds)
        + " |\n|---|"
        + "---|" * len(seeds)
        + "\n"
        + "".join(
            f"| {lb} | "
            + " | ".join(
                f"{float(r):.3f} / {100 * float(o):.1f}"
                for r, o in zip(by[lb, last_b]["mean_reward_per_seed"].split(), by[lb, last_b]["optimality_per_seed"].split())
            )
            + " |\n"
            for lb in labels
        )
    )
    lines.append("## Training time per setting (s, the recorder's clock)\n")
    lines.append(
        "| setting | "
        + " | ".join(f"seed {s}" for s in seeds)
        + " |\n|---|"
        + "---|" * len(seeds)
        + "\n"
        + "".join(
            f"| {lb} | " + " | ".join(f"{runs[s][lb][-1]['seconds']:.0f}" if runs[s][lb] else "-" for s in seeds) + " |\n"
            for lb in labels
        )
    )
    return "\n".join(lines)


def _mean_shares(runs: dict[int, dict[str, list[dict[str, Any]]]]) -> dict[str, list[dict[str, Any]]]:
    """Per setting and iteration, the reward-bin shares averaged over seeds (rows for :func:`plot_reward_proportions`)."""
    out = {}
    for label, per in _aligned(runs).items():
        rows = []
        for i, first in enumerate(per[0]):
            row = {"setting": label, "percentile": first["percentile"], "iteration": first["iteration"]}
            row.update({k: float(np.mean([rows_s[i][k] for rows_s in per])) for k in _BIN_KEYS})
            rows.append(row)
        out[label] = rows
    return out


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


# ---------------------------------------------------------------------- command line
def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``sb3-r2 ablation``."""
    p.add_argument("--out", default="ablation-results", help="output folder (default: ablation-results)")
    p.add_argument("--total-timesteps", type=positive_int, default=20_000, help="moves per setting (default: 20000)")
    p.add_argument("--simulations", type=positive_int, default=32, help="MCTS simulations per move (default: 32)")
    p.add_argument("--episodes-per-iteration", type=positive_int, default=50, help="games per iteration (default: 50)")
    g = p.add_mutually_exclusive_group()
    # default None, not 0: argparse does not see "--seed 0" as given when the value is the default object
    g.add_argument("--seed", type=non_negative_int, default=None, help="seed of every setting, one run in --out (default: 0)")
    g.add_argument(
        "--seeds",
        type=non_negative_int,
        nargs="+",
        default=None,
        metavar="S",
        help="several seeds: one run per seed in OUT/seed_S, then OUT/summary.md|csv and figures over the seeds",
    )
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
    common = dict(dim=args.dim, n_items=args.n_items, figures=not args.no_figures, **kwargs)
    if args.seeds is not None:
        _, summary = run_ablation_seeds(args.out, seeds=args.seeds, percentiles=args.percentiles, **common)
        last = {r["setting"]: r for r in summary}  # the last block of each setting
        for label, r in last.items():
            print(
                f"{label:>10}: iterations {r['first_iteration']}-{r['last_iteration']} over {r['n_seeds']} "
                f"seed{'s' if r['n_seeds'] > 1 else ''}: "
                f"mean reward {_pm(r['mean_reward_mean'], r['mean_reward_std'])}, "
                f"optimal {_pm(r['optimality_mean'], r['optimality_std'], 100, 1)}%"
            )
        print(f"wrote {args.out}/summary.md, summary.csv and figures in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        return 0
    results = run_ablation(args.out, percentiles=args.percentiles, seed=0 if args.seed is None else args.seed, **common)
    for label, rows in results.items():
        if rows:
            last = rows[-1]
            print(
                f"{label:>10}: {len(rows)} iterations, last mean reward {last['mean_reward']:.4f}, "
                f"optimal {100 * last['optimality']:.0f}%"
            )
    print(f"wrote {args.out}/curves.csv and figures in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0

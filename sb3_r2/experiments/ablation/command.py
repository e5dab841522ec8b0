"""``sb3-r2 ablation``: the runs (one seed or several, resumable per setting) and the command's flags."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_r2.common.validation import int_at_least
from sb3_r2.experiments.ablation.curves import _SUMMARY_COLUMNS, _write_csv, parse_percentile, read_curves
from sb3_r2.experiments.ablation.plots import plot_learning_curves, plot_learning_curves_seeds, plot_reward_proportions
from sb3_r2.experiments.ablation.recorder import GameRewardRecorder, setting_label
from sb3_r2.experiments.ablation.summary import _mean_shares, _pm, summarize_seeds, summary_markdown
from sb3_r2.experiments.argtypes import non_negative_int, percentile_or_none, positive_int
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.config import DEFAULTS, R2ZeroConfig

__all__ = ["ABLATION_CONFIG", "add_arguments", "run", "run_ablation", "run_ablation_seeds", "seed_folder"]

#: The R2Zero settings of the ablation: the paper's (sec. 5, :data:`~sb3_r2.r2zero.config.DEFAULTS`) but 32
#: simulations per move (300 in the paper) and torch's thread count (``sb3-r2 ablation --threads`` sets it); each
#: setting replaces its ``percentile``, and ``n_parallel_games`` is at most the games of an iteration.
ABLATION_CONFIG = dataclasses.replace(DEFAULTS, n_simulations=32, n_threads=None)

#: The keys of a run's ``settings.json``, in their order: the run's own and the config's that it always records
#: (a config field set otherwise than in :data:`ABLATION_CONFIG` is recorded after them).
_SETTINGS_KEYS = (
    "total_timesteps",
    "n_simulations",
    "episodes_per_iteration",
    "seed",
    "dim",
    "n_items",
    "reward_buffer_size",
    "replay_games",
    "batch_size",
    "gradient_steps",
    "learning_rate",
)

#: Quick pipeline check: 2 iterations of 4 games, 4 simulations per move, 5 gradient steps.
QUICK_TIMESTEPS = 80
QUICK = dataclasses.replace(ABLATION_CONFIG, n_simulations=4, episodes_per_iteration=4, gradient_steps=5, batch_size=16)


def _non_empty_distinct(parsed: list, given: Sequence, name: str, what: str) -> list:
    """``parsed`` (the values of ``given``), refused when empty or with a repeat."""
    if not parsed:
        raise ValueError(f"{name} must name at least one {what}")
    if len(set(parsed)) != len(parsed):
        raise ValueError(f"{name} must be distinct, got {list(given)!r}")
    return parsed


def _check_percentiles(percentiles: Sequence[float | str | None]) -> list[float | None]:
    return _non_empty_distinct([parse_percentile(p) for p in percentiles], percentiles, "percentiles", "setting")


def _settings(*, total_timesteps: int, seed: int, dim: int, n_items: int, config: R2ZeroConfig) -> dict[str, Any]:
    """The validated ``settings.json`` of one run (one seed)."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    if not isinstance(config, R2ZeroConfig):
        raise ValueError(f"config must be an R2ZeroConfig, got {type(config).__name__}")
    if callable(config.learning_rate) or not config.learning_rate > 0:
        raise ValueError(f"learning_rate must be a positive number, got {config.learning_rate!r}")
    own = {
        "total_timesteps": int_at_least(total_timesteps, 1, "total_timesteps"),
        "seed": int_at_least(seed, 0, "seed"),
        "dim": dim,
        "n_items": int_at_least(n_items, 1, "n_items"),
    }
    settings = {k: own[k] if k in own else getattr(config, k) for k in _SETTINGS_KEYS}
    settings["learning_rate"] = float(config.learning_rate)
    # the percentile is each setting's own; any other departure from the ablation's settings is recorded too
    other = config.as_dict().items()
    settings.update({k: v for k, v in other if k not in settings and k != "percentile" and v != getattr(ABLATION_CONFIG, k)})
    odd = next((k for k, v in settings.items() if callable(v)), None)
    if odd is not None:
        raise ValueError(f"{odd} must be a number for the ablation (settings.json records it), got a function")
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
    seed: int = 0,
    dim: int = 2,
    n_items: int = 10,
    config: R2ZeroConfig = ABLATION_CONFIG,
    figures: bool = True,
    verbose: int = 1,
) -> dict[str, list[dict[str, Any]]]:
    """Train R2Zero once per percentile (sec. 5.1) and write the curves and fig. 2-3 under ``out_dir``.

    Every setting starts from the same seed (same network initialisation and instance stream) and differs
    only in ``percentile``; the other parameters are ``config``'s (:data:`ABLATION_CONFIG`: sec. 5, except
    ``n_simulations``, 300 in the paper, and the budget).

    :param out_dir: output folder (created).
    :param percentiles: settings; ``None`` or ``"none"`` is Rank-Free.
    :param total_timesteps: moves per setting (whole iterations of ``episodes_per_iteration * n_items``).
    :param seed: seed of every setting.
    :param dim: 2 (the paper's fig. 3) or 3.
    :param n_items: items per instance (the paper: 10).
    :param config: R2Zero's settings (its ``percentile`` is replaced by each setting's; its ``learning_rate`` must be a
        positive number); ``settings.json`` records those of :data:`_SETTINGS_KEYS` and any other that differs from
        :data:`ABLATION_CONFIG`.
    :param figures: write the two PNGs (needs matplotlib).
    :param verbose: 1 prints progress.
    :return: ``{label: rows}`` per setting, in the order given.
    :raises ValueError: bad arguments, or ``out_dir`` holds a run with other settings.
    """
    import gymnasium as gym

    pcts = _check_percentiles(percentiles)
    settings = _settings(total_timesteps=total_timesteps, seed=seed, dim=dim, n_items=n_items, config=config)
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
        run_config = dataclasses.replace(
            config, percentile=pct, n_parallel_games=min(config.n_parallel_games, config.episodes_per_iteration)
        )
        model = R2Zero("SetPolicy", env, **run_config.as_dict(), seed=settings["seed"], device="cpu")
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
    return _non_empty_distinct([int_at_least(s, 0, "each seed") for s in seeds], seeds, "seeds", "seed")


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
    :param kwargs: the other parameters of :func:`run_ablation` (``total_timesteps``, ``dim``, ``n_items``,
        ``config``), the same for every seed.
    :return: ``({seed: {label: rows}}, summary rows)``.
    :raises ValueError: bad arguments, or a folder holds a run with other settings.
    """
    if "seed" in kwargs:
        raise ValueError("run_ablation_seeds takes seeds=[...], not seed=")
    seed_list = _check_seeds(seeds)
    _check_percentiles(percentiles)
    block = int_at_least(block, 1, "block")
    run_kwargs = _with_defaults(kwargs)
    per_seed = {s: _settings(seed=s, **run_kwargs) for s in seed_list}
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
        runs[s] = run_ablation(
            seed_folder(root, s), percentiles=percentiles, seed=s, figures=figures, verbose=verbose, **run_kwargs
        )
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
        config=dataclasses.replace(
            ABLATION_CONFIG, n_simulations=args.simulations, episodes_per_iteration=args.episodes_per_iteration
        ),
    )
    if args.quick:
        kwargs.update(total_timesteps=QUICK_TIMESTEPS, config=QUICK)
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

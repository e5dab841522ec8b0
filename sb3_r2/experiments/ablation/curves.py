"""The ablation's CSV files: the learning curves (``curves*.csv``) and the seed summary (``summary.csv``)."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from sb3_r2.common.files import atomic_path
from sb3_r2.experiments.ablation.recorder import _BIN_KEYS

__all__ = ["parse_percentile", "read_curves", "read_summary"]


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


_SUMMARY_METRICS = ["mean_reward", "optimality", *_BIN_KEYS]


_SUMMARY_COLUMNS = ["setting", "percentile", "block", "first_iteration", "last_iteration", "seeds", "n_seeds"]
_SUMMARY_COLUMNS += [f"{k}_{stat}" for k in _SUMMARY_METRICS for stat in ("mean", "std")]
_SUMMARY_COLUMNS += ["mean_reward_per_seed", "optimality_per_seed"]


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


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str] | None = None) -> None:
    """``rows`` as CSV with ``columns`` (default: the curves' :data:`_COLUMNS`); Rank-Free's percentile as ``none``."""
    columns = _COLUMNS if columns is None else columns
    # atomic: a setting's CSV exists only once the setting has finished (and two runs never share a temporary name)
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for row in rows:
            w.writerow({k: "none" if k == "percentile" and row.get(k) is None else row.get(k, "") for k in columns})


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

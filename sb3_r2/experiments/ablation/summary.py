"""Aggregation of the ablation over seeds: 10-iteration blocks, mean and std over seeds, and ``summary.md``."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_r2.common.validation import int_at_least
from sb3_r2.experiments.ablation.curves import _SUMMARY_METRICS
from sb3_r2.experiments.ablation.recorder import _BIN_KEYS, REWARD_BINS

__all__ = ["summarize_seeds", "summary_markdown"]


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
    block = int_at_least(block, 1, "block")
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

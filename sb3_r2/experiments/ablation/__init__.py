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

from sb3_r2.experiments.ablation.command import (
    ABLATION_CONFIG,
    add_arguments,
    run,
    run_ablation,
    run_ablation_seeds,
    seed_folder,
)
from sb3_r2.experiments.ablation.curves import parse_percentile, read_curves, read_summary
from sb3_r2.experiments.ablation.plots import plot_learning_curves, plot_learning_curves_seeds, plot_reward_proportions
from sb3_r2.experiments.ablation.recorder import REWARD_BINS, GameRewardRecorder, reward_shares, setting_label
from sb3_r2.experiments.ablation.summary import summarize_seeds, summary_markdown

__all__ = [
    "ABLATION_CONFIG",
    "REWARD_BINS",
    "GameRewardRecorder",
    "add_arguments",
    "parse_percentile",
    "plot_learning_curves",
    "plot_learning_curves_seeds",
    "plot_reward_proportions",
    "read_curves",
    "read_summary",
    "reward_shares",
    "run",
    "run_ablation",
    "run_ablation_seeds",
    "seed_folder",
    "setting_label",
    "summarize_seeds",
    "summary_markdown",
]

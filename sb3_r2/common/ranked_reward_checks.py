"""Warnings for the ways the ranked-reward wrappers (:mod:`sb3_r2.common.ranked_reward`) are easily misused.

Each wrapper warns at most once per kind, when the evidence is in (an episode's end), never at construction:

* :class:`MissingMonitorWarning`: no SB3 ``Monitor`` inside :class:`RankedRewardWrapper` (``VecMonitor``, or any
  wrapper that fills ``info["episode"]``, inside ``VecRankedReward``), so SB3 adds one outside and
  ``rollout/ep_rew_mean`` logs the ranked ``+-1`` instead of the raw return. Gymnasium's ``RecordEpisodeStatistics``
  does not count inside ``RankedRewardWrapper``: SB3 recognises only its own ``Monitor`` and adds one outside anyway;
* :class:`TiedThresholdWarning`: most of the buffer equals the threshold, so the ranked reward of most episodes is
  the tie coin (R2 paper, eq. 2): a return with few distinct values, like FrozenLake's 0/1, or episodes truncated
  before their reward (R2Zero's own buffer is watched too);
* :class:`UnrankedTruncationWarning`: with ``rank_truncated=False`` every episode so far was truncated, so none
  was ranked and every reward is 0.

All are :class:`RankedRewardWarning`, a ``UserWarning``; filter one kind by its class.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

__all__ = [
    "MissingMonitorWarning",
    "RankedRewardWarning",
    "RankedRewardWatch",
    "TiedThresholdWarning",
    "UnrankedTruncationWarning",
]

#: a tie share above this is "most of the buffer"
TIE_SHARE = 0.5
#: the tie share is judged once the buffer holds at least this many returns (fewer say little)
TIE_MIN_VALUES = 20
#: episodes, all truncated, after which ``rank_truncated=False`` is called out
TRUNCATED_EPISODES = 10


class RankedRewardWarning(UserWarning):
    """A ranked-reward wrapper is set up so that it cannot do what it is meant to."""


class MissingMonitorWarning(RankedRewardWarning):
    """No episode statistics inside the wrapper: SB3 would log ranked rewards as ``ep_rew_mean``."""


class TiedThresholdWarning(RankedRewardWarning):
    """Most returns tie the threshold: the ranked reward is mostly a coin flip."""


class UnrankedTruncationWarning(RankedRewardWarning):
    """Every episode was truncated and ``rank_truncated=False``: nothing is ranked."""


class RankedRewardWatch:
    """What one wrapper has seen; :meth:`episode_end` warns once per kind.

    :param owner: the wrapper's class name, for the messages.
    :param monitor: the name of the statistics wrapper to put inside (``"Monitor"`` or ``"VecMonitor"``).
    """

    def __init__(self, owner: str, monitor: str) -> None:
        self.owner, self.monitor = owner, monitor
        self._warned: set[type] = set()
        self._terminated = self._truncated = 0

    def _warn(self, category: type[RankedRewardWarning], message: str) -> None:
        if category not in self._warned:
            self._warned.add(category)
            warnings.warn(f"{self.owner}: {message}", category, stacklevel=4)

    def episode_end(
        self, info: dict[str, Any], *, truncated: bool, rank_truncated: bool, buffer: Any, sb3_monitor: bool | None = None
    ) -> None:
        """Called at every episode end, after the episode was ranked (or not).

        :param info: the inner env's last ``info`` (before the wrapper's keys).
        :param truncated: the episode ended by truncation only.
        :param rank_truncated: the wrapper's setting.
        :param buffer: the wrapper's :class:`~sb3_r2.common.ranked_reward.RankedRewardBuffer`.
        :param sb3_monitor: whether an SB3 ``Monitor`` is inside the wrapper (``None``: not known, as for a
            ``VecEnv``, whose ``info["episode"]`` SB3 reads whoever wrote it).
        """
        if "episode" not in info:
            self._warn(
                MissingMonitorWarning,
                f"no {self.monitor} inside it (the episode's info has no 'episode'), so SB3 adds one outside and "
                f"rollout/ep_rew_mean logs the ranked +-1, not the raw return: wrap as {self.owner}({self.monitor}(env))",
            )
        elif sb3_monitor is False:
            self._warn(
                MissingMonitorWarning,
                f"no {self.monitor} inside it: the 'episode' of its info comes from another wrapper (gymnasium's "
                f"RecordEpisodeStatistics?), which SB3 does not recognise, so SB3 still adds a {self.monitor} outside and "
                f"rollout/ep_rew_mean logs the ranked +-1, not the raw return: wrap as {self.owner}({self.monitor}(env))",
            )
        if truncated:
            self._truncated += 1
        else:
            self._terminated += 1
        if not rank_truncated and self._terminated == 0 and self._truncated == TRUNCATED_EPISODES:
            self._warn(
                UnrankedTruncationWarning,
                f"all {TRUNCATED_EPISODES} episodes so far ended by truncation (a TimeLimit?) and rank_truncated=False: "
                "none was ranked and every reward is 0; pass rank_truncated=True or raise the step limit",
            )
        if buffer.percentile is None or len(buffer) < TIE_MIN_VALUES or TiedThresholdWarning in self._warned:
            return
        thr = buffer.threshold()
        if buffer.max_reward is not None and thr >= buffer.max_reward:
            return  # ties at max_reward rank +1: no coin
        share = float(np.mean(buffer.values == thr))
        if share > TIE_SHARE:
            if self._truncated > self._terminated:  # e.g. a TimeLimit that stops every episode before its reward
                cause = (
                    f"{self._truncated} of the {self._truncated + self._terminated} episodes so far ended by truncation "
                    "(a TimeLimit, max_episode_steps?), before the reward an episode earns at its end: raise the step "
                    "limit"
                )
            else:
                cause = (
                    "the return has too few distinct values (e.g. 0/1) to rank episodes; use a finer return, or "
                    "max_reward= so that the best return always ranks +1"
                )
            self._warn(
                TiedThresholdWarning,
                f"{100 * share:.0f}% of the {len(buffer)} returns in the buffer equal the threshold {thr:g}, so most "
                f"ranked rewards are the tie coin: {cause}",
            )

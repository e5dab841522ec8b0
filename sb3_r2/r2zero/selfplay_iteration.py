"""What one iteration of self-play gives :class:`~sb3_r2.r2zero.R2Zero` to log, played in-process
(:mod:`sb3_r2.r2zero.selfplay`) or on Ray workers (:mod:`sb3_r2.r2zero.distributed_selfplay`)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["SelfPlayIteration"]


@dataclass
class SelfPlayIteration:
    """One iteration's self-play: the ranking of its games and what its searches cost.

    :param ranked: the ranked reward ``z`` of every finished game, in the order they were ranked.
    :param thresholds: the ranking threshold of each of those games.
    :param simulations: simulations its searches ran.
    :param search_s: seconds they took.
    :param stats: further ``time/`` statistics of the path that played it (the workers' utilisation ...).
    :param stopped: a callback stopped training before the iteration ended.
    """

    ranked: list[float] = field(default_factory=list)
    thresholds: list[float] = field(default_factory=list)
    simulations: int = 0
    search_s: float = 0.0
    stats: dict[str, float] = field(default_factory=dict)
    stopped: bool = False

    def add(self, z: float, threshold: float) -> None:
        """Record a ranked game."""
        self.ranked.append(z)
        self.thresholds.append(threshold)

"""A saved ranking threshold on the scale of the network's own tours (the TSP, issue 29).

During self-play the ranked-reward buffer (eq. 2 of the R2 paper) holds the returns of games played *with*
exploration (Gumbel draws at every root, or sampled moves); at inference the same network plays without it, and
its tours are better. On the TSP, with 20 to 50 moves of noise per game, the gap is large: the shipped
``tsp_20.zip`` saved the threshold -1.06 (a tour within 1.06 times the nearest-neighbour tour "wins") while its
greedy tours average about 1.005 times it, so nearly every tour the inference search reaches ranks ``+1`` and its
terminal values carry no information (docs/tsp.md).

:func:`calibrate_threshold` refills the buffer with the returns of the network's own noise-free tours (the greedy
policy, masked argmax at every move) on ``buffer_size`` fresh instances of the training env's distribution, so
that the saved ``alpha`` percentile ranks about ``100 - alpha`` per cent of those tours ``+1``: the threshold the
model carries is then one its inference play meets as often as eq. 2 intends. A resumed training run starts from
that stricter buffer, which its own self-play games replace within ``buffer_size`` games.
"""

from __future__ import annotations

from typing import Any

from sb3_r2.problems.tsp import greedy_returns

__all__ = ["calibrate_threshold", "greedy_returns"]


def calibrate_threshold(model: Any, n_cities: int, *, seed: int = 0x7459) -> float:
    """Replace the contents of ``model.reward_buffer`` by the returns of ``buffer_size`` greedy tours
    (:func:`greedy_returns`) and return the new threshold.

    :param model: a TSP :class:`~sb3_r2.r2zero.R2Zero` with a ranking percentile (not Rank-Free).
    :param n_cities: cities of the instances (the training env's).
    :param seed: first seed of the instances (distinct from training's resets by default).
    :raises ValueError: a Rank-Free model (it has no threshold).
    """
    buf = model.reward_buffer
    if buf.percentile is None:
        raise ValueError("a Rank-Free model (percentile None) has no threshold to calibrate")
    for v in greedy_returns(model, n_cities, buf.buffer_size, seed=seed):
        buf.add(float(v))  # buffer_size new values push every old one out
    return buf.threshold()

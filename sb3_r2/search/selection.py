"""Action selection for :class:`sb3_r2.search.mcts.BatchedMCTS`, as pure array functions (mctx style).

The search gathers the statistics of the ``n`` nodes it is at (one per tree) into a :class:`NodeStats` of
``(n, K)`` rows and asks a :class:`Selection` for one action per row: its ``root`` function at the root
(which also sees the per-search :class:`RootData`), its ``interior`` function below. The batched wave and
the one-tree descent call the same functions (the latter on ``(1, K)`` rows), so the two build the same
tree. A :class:`Selection` also holds the root-prior transform (Dirichlet noise for PUCT, the Gumbel draw
for Gumbel AlphaZero, :mod:`sb3_r2.search.gumbel`), the summary of a finished search (policy target and
selected action) and the move rule of a search with noise (as mctx's policies return the action to play), so that no
caller tells the searches apart by name.

This module holds PUCT (AlphaZero; R2 paper sec. 4, Algorithm 1):
``argmax_a Q(s, a) + c_puct P(s, a) sqrt(N(s)) / (1 + N(s, a))``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "PAPER_SEARCH",
    "SEARCH_KINDS",
    "SEARCH_SETTINGS",
    "MoveChooser",
    "NodeStats",
    "RootData",
    "RootInit",
    "Selection",
    "dirichlet_noise",
    "puct",
    "puct_selection",
    "sample_visits",
    "selected_action",
    "visit_policy",
]

#: the searches :func:`sb3_r2.search.mcts.make_search` builds (here, not in mcts: the CLI reads it without torch)
SEARCH_KINDS = ("puct", "gumbel")
#: the R2 paper's search (sec. 4), the one every shipped model was trained with
PAPER_SEARCH = "puct"
#: the settings each search reads, by kind (the keyword arguments of :func:`puct` and
#: :func:`~sb3_r2.search.gumbel.gumbel`); :func:`~sb3_r2.search.mcts.make_search` passes each its own
SEARCH_SETTINGS: dict[str, tuple[str, ...]] = {
    "puct": ("c_puct", "dirichlet_alpha", "dirichlet_fraction"),
    "gumbel": ("max_considered_actions", "gumbel_scale", "c_visit", "c_scale"),
}

_NEG = np.finfo(np.float64).min


class NodeStats(NamedTuple):
    """Statistics of ``n`` nodes (one per tree) and their ``K`` children, as the selection functions see them."""

    prior: np.ndarray  #: (n, K) float32 ``P(s, a)`` summing to 1 over legal actions, ``-1`` on illegal ones
    q: np.ndarray  #: (n, K) float64 ``Q(s, a)``: child mean value, a terminal child's terminal value, else the node's mean
    child_visits: np.ndarray  #: (n, K) int ``N(s, a)``
    visits: np.ndarray  #: (n,) int ``N(s) = 1 + sum_a N(s, a)`` (the node's own evaluation counts once)
    raw_value: np.ndarray  #: (n,) float64 the leaf evaluator's value of the node


class RootData(NamedTuple):
    """What a search call fixed at its roots, rows aligned with the searched trees."""

    gumbel: np.ndarray  #: (n, K) float64 Gumbel draws ``g`` (zeros without noise, or for PUCT)
    considered: np.ndarray  #: (n, K) bool actions the root may select (PUCT: the legal ones)
    schedule: np.ndarray  #: (n, S) int64 Gumbel: the considered visit count of each of the S simulations
    call_visits: np.ndarray  #: (n, K) int64 root-child visits made during this search call


class RootInit(NamedTuple):
    """The root-prior transform's result; ``None`` fields take PUCT's defaults (no Gumbel, all legal, no schedule)."""

    prior: np.ndarray  #: (n, K) float64 root priors to search with, ``-1`` on illegal actions
    gumbel: np.ndarray | None = None
    considered: np.ndarray | None = None
    schedule: np.ndarray | None = None


#: ``(prior (n, K), rng, *, add_noise, n_simulations) -> RootInit``
RootTransform = Callable[..., RootInit]
#: ``(search output, row of the game in it, move index t of that game) -> action`` to play; the search output is a
#: :class:`~sb3_r2.search.mcts.SearchOutput`.
MoveChooser = Callable[[Any, int, int], int]


def selected_action(out: Any, row: int, t: int) -> int:
    """The search's own choice (PUCT: most visited; Gumbel: the surviving action of sequential halving)."""
    return int(out.selected_action[row])


def sample_visits(rng: np.random.Generator, temperature: float | Callable[[int], float]) -> MoveChooser:
    """AlphaZero's self-play move: sample ``a ~ N(root, a)^(1/tau)`` (R2 paper, Algorithm 1: "sample ``a_t ~ pi``").

    :param rng: one ``rng.choice`` draw per move where ``tau > 0``.
    :param temperature: ``tau``, a float or a function of the move index ``t``; ``0`` plays the most visited.
    """

    def choose(out: Any, row: int, t: int) -> int:
        tau = float(temperature(t)) if callable(temperature) else float(temperature)
        play = visit_policy(out.visit_counts[row : row + 1], tau)[0]
        return int(rng.choice(len(play), p=play)) if tau > 0 else int(play.argmax())

    return choose


def _search_choice(rng: np.random.Generator, temperature: float | Callable[[int], float]) -> MoveChooser:
    return selected_action


class Selection(NamedTuple):
    """A search algorithm, as the functions the tree search is parameterised by.

    :param root_init: root-prior transform, called once per :meth:`~sb3_r2.search.mcts.BatchedMCTS.search`.
    :param root: ``(NodeStats, RootData) -> actions (n,)`` at the roots; ``None``: ``interior`` there too.
    :param interior: ``NodeStats -> actions (n,)`` below the roots.
    :param summarize: ``(NodeStats, RootData) -> (policy_target (n, K), selected_action (n,))`` of the roots.
    :param name: ``"puct"`` or ``"gumbel"``.
    :param move_rule: ``(rng, temperature) -> MoveChooser``, the move played after a search with noise (self-play);
        without noise the search's own choice (:func:`selected_action`) is played. Default: that choice too.
    """

    root_init: RootTransform
    root: Callable[[NodeStats, RootData], np.ndarray] | None
    interior: Callable[[NodeStats], np.ndarray]
    summarize: Callable[[NodeStats, RootData], tuple[np.ndarray, np.ndarray]]
    name: str
    move_rule: Callable[[np.random.Generator, float | Callable[[int], float]], MoveChooser] = _search_choice


def visit_policy(counts: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """MCTS-improved policy ``pi(a|s) ∝ N(s, a)^(1/temperature)`` (Algorithm 1).

    :param counts: root visit counts, shape ``(B, K)``.
    :param temperature: ``0`` gives a one-hot on the most visited action (lowest index on ties).
    :return: ``(B, K)`` float64 rows summing to 1.
    """
    counts = np.asarray(counts, dtype=np.float64)
    if temperature == 0:
        out = np.zeros_like(counts)
        out[np.arange(len(counts)), counts.argmax(axis=1)] = 1.0
        return out
    top = counts.max(axis=1, keepdims=True)
    w = (counts / np.where(top > 0, top, 1.0)) ** (1.0 / temperature) if temperature != 1 else counts.copy()
    total = w.sum(axis=1, keepdims=True)
    return w / np.where(total > 0, total, 1.0)


def puct_selection(
    *, prior: np.ndarray, q: np.ndarray, child_visits: np.ndarray, parent_visits: np.ndarray, c_puct: float
) -> np.ndarray:
    """PUCT: ``argmax_a Q(s, a) + c_puct P(s, a) sqrt(N(s)) / (1 + N(s, a))`` over legal actions (lowest index on ties).

    :param prior: ``(n, K)`` priors, ``-1`` on illegal actions (float32 as stored; the arithmetic order is fixed,
        so that every caller gets the same floats).
    :param q: ``(n, K)`` action values.
    :param child_visits: ``(n, K)`` ``N(s, a)``.
    :param parent_visits: ``(n,)`` ``N(s)``.
    :param c_puct: exploration constant.
    :return: ``(n,)`` int64 actions.
    """
    score = q + c_puct * prior * (np.sqrt(parent_visits)[:, None] / (1.0 + child_visits))
    return np.where(prior >= 0, score, _NEG).argmax(axis=1)


def dirichlet_noise(prior: np.ndarray, rng: np.random.Generator, *, alpha: float, fraction: float) -> np.ndarray:
    """AlphaZero's root exploration: ``(1 - fraction) P + fraction Dir(alpha)`` on the legal actions of each row.

    Rows with one legal action are left alone (and draw nothing); rows draw in order, one Dirichlet each.

    :param prior: ``(n, K)`` priors, ``-1`` on illegal actions.
    :return: ``(n, K)`` float64 noisy priors, ``-1`` on illegal actions.
    """
    p = np.asarray(prior, dtype=np.float64).copy()
    if fraction <= 0:
        return p
    for i in range(len(p)):
        legal = p[i] >= 0
        m = int(legal.sum())
        if m > 1:
            p[i, legal] = (1 - fraction) * p[i, legal] + fraction * rng.dirichlet(np.full(m, alpha))
    return p


def puct(*, c_puct: float = 1.25, dirichlet_alpha: float = 0.3, dirichlet_fraction: float = 0.25) -> Selection:
    """PUCT search (AlphaZero): Dirichlet root noise when searching with noise, PUCT at every node, and the
    visit counts as the policy target (temperature 1) with the most visited action selected (lowest index on ties);
    self-play samples its move from the visit counts (:func:`sample_visits`).

    :param c_puct: PUCT exploration constant.
    :param dirichlet_alpha: concentration of the root noise.
    :param dirichlet_fraction: weight of the root noise (``0`` disables it).
    """
    c = float(c_puct)

    def root_init(prior: np.ndarray, rng: np.random.Generator, *, add_noise: bool, n_simulations: int) -> RootInit:
        if add_noise and dirichlet_fraction > 0:
            return RootInit(dirichlet_noise(prior, rng, alpha=float(dirichlet_alpha), fraction=float(dirichlet_fraction)))
        return RootInit(np.asarray(prior, dtype=np.float64))

    def interior(s: NodeStats) -> np.ndarray:
        return puct_selection(prior=s.prior, q=s.q, child_visits=s.child_visits, parent_visits=s.visits, c_puct=c)

    def summarize(s: NodeStats, r: RootData) -> tuple[np.ndarray, np.ndarray]:
        return visit_policy(s.child_visits), np.asarray(s.child_visits).argmax(axis=1).astype(np.int64)

    return Selection(root_init, None, interior, summarize, "puct", sample_visits)

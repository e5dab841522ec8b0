"""Gumbel AlphaZero's selection (Danihelka, Guez, Schrittwieser, Silver: "Policy improvement by planning with
Gumbel", ICLR 2022), as numpy array functions for :class:`sb3_r2.search.mcts.BatchedMCTS`.

Written after DeepMind's mctx (``mctx/_src/policies.py``: ``gumbel_muzero_policy`` and its root and interior
selection in ``action_selection.py``; ``seq_halving.py``; ``qtransforms.qtransform_completed_by_mix_value``):

* **Root.** ``m = min(max_considered_actions, n_legal)`` actions are sampled without replacement by
  Gumbel-top-k on the logits ``log P``: the ``m`` largest ``g + logits`` with ``g = gumbel_scale * Gumbel(0, 1)``
  (``g = 0`` without noise: the ``m`` most likely actions). Sequential halving splits the budget across them
  (:func:`sequence_of_considered_visits`); each simulation visits, among the considered actions whose visit
  count *in this search call* equals the scheduled one, the one maximising ``g + logits + sigma(q)``.
  A reused tree keeps its statistics for ``q``, but the halving schedule restarts at every call.
* **Played action:** the argmax of ``g + logits + sigma(completed q)`` among the most visited considered actions.
* **Policy target:** ``softmax(logits + sigma(completed q))`` over legal actions.
* **Interior nodes:** the deterministic ``argmax_a pi'(a) - N(a) / (1 + sum_b N(b))`` with
  ``pi' = softmax(logits + sigma(completed q))``, which makes the visit counts follow the improved policy.

``sigma(q) = (c_visit + max_b N(b)) * c_scale * q`` on Q values completed with mctx's mixed value for unvisited
children and rescaled to ``[0, 1]`` per node by their min and max over legal actions.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from sb3_r2.search.selection import NodeStats, RootData, RootInit, Selection

__all__ = [
    "completed_q",
    "gumbel",
    "gumbel_interior_selection",
    "gumbel_root_selection",
    "masked_logits",
    "policy_improvement",
    "score_considered",
    "sequence_of_considered_visits",
    "sigma_q",
]

_TINY = np.finfo(np.float64).tiny


def sequence_of_considered_visits(max_num_considered_actions: int, num_simulations: int) -> tuple[int, ...]:
    """Sequential halving's schedule (mctx ``seq_halving.get_sequence_of_considered_visits``).

    Simulation ``i`` visits a considered action whose visit count is ``sequence[i]``; every phase gives each
    remaining action ``max(1, n / (ceil(log2 m) * remaining))`` visits, then halves the remaining actions (down to 2).

    :param max_num_considered_actions: ``m``, the number of actions considered at the root.
    :param num_simulations: ``n``.
    :return: ``n`` visit counts.
    """
    if max_num_considered_actions <= 1:
        return tuple(range(num_simulations))
    log2max = int(math.ceil(math.log2(max_num_considered_actions)))
    sequence: list[int] = []
    visits = [0] * max_num_considered_actions
    num_considered = max_num_considered_actions
    while len(sequence) < num_simulations:
        num_extra_visits = max(1, int(num_simulations / (log2max * num_considered)))
        for _ in range(num_extra_visits):
            sequence.extend(visits[:num_considered])
            for i in range(num_considered):
                visits[i] += 1
        num_considered = max(2, num_considered // 2)
    return tuple(sequence[:num_simulations])


@lru_cache(maxsize=256)
def _schedule(m: int, n: int) -> np.ndarray:
    out = np.asarray(sequence_of_considered_visits(m, n), dtype=np.int64)
    out.flags.writeable = False
    return out


def masked_logits(prior: np.ndarray) -> np.ndarray:
    """``log P`` on legal actions (``P >= 0``; a zero prior gives ``log(tiny)``, finite), ``-inf`` on illegal ones.

    :param prior: ``(n, K)`` priors, ``-1`` on illegal actions.
    :return: ``(n, K)`` float64 logits.
    """
    p = np.asarray(prior, dtype=np.float64)
    return np.where(p >= 0, np.log(np.maximum(p, _TINY)), -np.inf)


def _softmax(logits: np.ndarray) -> np.ndarray:
    """Row softmax; ``-inf`` entries get probability 0 (each row needs one finite entry)."""
    z = logits - logits.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def _transform(
    prior: np.ndarray, q: np.ndarray, child_visits: np.ndarray, raw_value: np.ndarray, c_visit: float, c_scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One pass for a node batch: ``(legal, logits, completed q, sigma(completed q))``, each ``(n, K)``.

    The selection functions run this at every node of every simulation, so it shares its intermediate arrays.
    """
    p = np.asarray(prior, dtype=np.float64)
    legal = p >= 0
    p_safe = np.maximum(p, _TINY)
    logits = np.where(legal, np.log(p_safe), -np.inf)
    visited = child_visits > 0
    n_sum = child_visits.sum(axis=1)
    # mixed value; tiny instead of 0 for a visited child's prior: its weight stays positive, so never 0/0
    w = np.where(visited, p_safe, 0.0)
    w_sum = w.sum(axis=1)
    weighted_q = (w * q).sum(axis=1) / np.where(w_sum > 0, w_sum, 1.0)
    mixed = (np.asarray(raw_value, dtype=np.float64) + n_sum * weighted_q) / (n_sum + 1)
    cq = np.where(visited, q, mixed[:, None])
    lo = np.where(legal, cq, np.inf).min(axis=1, keepdims=True)
    hi = np.where(legal, cq, -np.inf).max(axis=1, keepdims=True)
    scale = (c_visit + child_visits.max(axis=1, keepdims=True)) * c_scale / np.maximum(hi - lo, 1e-8)
    sigma = np.where(legal, (cq - lo) * scale, 0.0)
    return legal, logits, np.where(legal, cq, -np.inf), sigma


def completed_q(*, q: np.ndarray, child_visits: np.ndarray, prior: np.ndarray, raw_value: np.ndarray) -> np.ndarray:
    """Children's Q with unvisited legal children completed by mctx's mixed value (``_complete_qvalues``,
    ``_compute_mixed_value``): ``(v + sum_b N(b) * sum_{visited a} P(a) q(a) / sum_{visited a} P(a)) / (1 + sum N)``,
    an estimate of the node's value under its prior that uses the visited children's Q.

    :param q: ``(n, K)`` children's Q (read only where visited).
    :param child_visits: ``(n, K)``.
    :param prior: ``(n, K)``, ``-1`` on illegal actions.
    :param raw_value: ``(n,)`` the evaluator's value of the node.
    :return: ``(n, K)`` float64, ``-inf`` on illegal actions.
    """
    return _transform(prior, q, child_visits, raw_value, 0.0, 1.0)[2]


def sigma_q(
    *,
    q: np.ndarray,
    child_visits: np.ndarray,
    prior: np.ndarray,
    raw_value: np.ndarray,
    c_visit: float = 50.0,
    c_scale: float = 1.0,
) -> np.ndarray:
    """``sigma(completed q) = (c_visit + max_b N(b)) * c_scale * rescaled q`` (mctx ``qtransform_completed_by_mix_value``),
    with the completed Q rescaled to ``[0, 1]`` by its min and max over the row's legal actions (epsilon 1e-8).

    :return: ``(n, K)`` float64, 0 on illegal actions.
    """
    return _transform(prior, q, child_visits, raw_value, c_visit, c_scale)[3]


def policy_improvement(logits: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """The improved policy ``softmax(logits + sigma(completed q))``: ``(n, K)`` rows summing to 1, 0 on illegal actions."""
    return _softmax(logits + sigma)


def score_considered(
    considered_visit: np.ndarray, gumbel: np.ndarray, logits: np.ndarray, sigma: np.ndarray, visit_counts: np.ndarray
) -> np.ndarray:
    """mctx ``seq_halving.score_considered``: ``max(-1e9, g + logits + sigma)`` where ``N(a) == considered_visit``, else -inf.

    :param considered_visit: ``(n,)`` the visit count an action must have to be chosen.
    :param gumbel: ``(n, K)``; :param logits: ``(n, K)`` (``-inf`` on illegal actions); :param sigma: ``(n, K)``;
    :param visit_counts: ``(n, K)`` the counts compared with ``considered_visit``.
    :return: ``(n, K)`` scores.
    """
    logits = logits - logits.max(axis=1, keepdims=True)
    penalty = np.where(visit_counts == np.asarray(considered_visit)[:, None], 0.0, -np.inf)
    return np.maximum(-1e9, gumbel + logits + sigma) + penalty


def _masked_argmax(score: np.ndarray, mask: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``argmax`` of ``score`` over ``mask``; rows with no finite score use ``fallback`` (same mask)."""
    s = np.where(mask, score, -np.inf)
    a = s.argmax(axis=1)
    dead = np.isneginf(s[np.arange(len(s)), a])
    if dead.any():
        a[dead] = np.where(mask[dead], fallback[dead], -np.inf).argmax(axis=1)
    return a.astype(np.int64)


def gumbel_root_selection(
    *,
    prior: np.ndarray,
    q: np.ndarray,
    child_visits: np.ndarray,
    raw_value: np.ndarray,
    gumbel: np.ndarray,
    considered: np.ndarray,
    considered_visit: np.ndarray,
    call_visits: np.ndarray,
    c_visit: float = 50.0,
    c_scale: float = 1.0,
) -> np.ndarray:
    """Sequential halving at the root (mctx ``gumbel_muzero_root_action_selection``).

    :param prior: ``(n, K)``, ``-1`` on illegal actions; :param q: ``(n, K)``; :param child_visits: ``(n, K)`` all
        visits (for ``sigma``); :param raw_value: ``(n,)``.
    :param gumbel: ``(n, K)`` this search's draws; :param considered: ``(n, K)`` bool, the Gumbel-top-m actions.
    :param considered_visit: ``(n,)`` the schedule's visit count for this simulation.
    :param call_visits: ``(n, K)`` visits made during this search call.
    :return: ``(n,)`` int64 actions, always considered ones.
    """
    _, logits, _, sig = _transform(prior, q, child_visits, raw_value, c_visit, c_scale)
    score = score_considered(considered_visit, gumbel, logits, sig, call_visits)
    return _masked_argmax(score, considered, gumbel + logits + sig)


def gumbel_interior_selection(
    *,
    prior: np.ndarray,
    q: np.ndarray,
    child_visits: np.ndarray,
    raw_value: np.ndarray,
    c_visit: float = 50.0,
    c_scale: float = 1.0,
) -> np.ndarray:
    """Gumbel MuZero's deterministic interior selection, ``argmax_a pi'(a) - N(a) / (1 + sum_b N(b))`` over legal actions.

    :return: ``(n,)`` int64 actions.
    """
    legal, logits, _, sig = _transform(prior, q, child_visits, raw_value, c_visit, c_scale)
    score = _softmax(logits + sig) - child_visits / (1.0 + child_visits.sum(axis=1, keepdims=True))
    return np.where(legal, score, -np.inf).argmax(axis=1)


def gumbel(
    *, max_considered_actions: int = 16, gumbel_scale: float = 1.0, c_visit: float = 50.0, c_scale: float = 1.0
) -> Selection:
    """Gumbel AlphaZero as a :class:`~sb3_r2.search.selection.Selection` (no Dirichlet noise: the Gumbel draw explores,
    so self-play plays the search's own choice, as after a search without noise).

    :param max_considered_actions: ``m``, the most actions sequential halving considers at the root.
    :param gumbel_scale: scale of the Gumbel draws when searching with noise.
    :param c_visit: ``sigma``'s visit offset (mctx ``maxvisit_init``).
    :param c_scale: ``sigma``'s scale (mctx ``value_scale``).
    """
    if max_considered_actions < 1:
        raise ValueError(f"max_considered_actions must be >= 1, got {max_considered_actions}")
    m_max, scale, cv, cs = int(max_considered_actions), float(gumbel_scale), float(c_visit), float(c_scale)

    def root_init(prior: np.ndarray, rng: np.random.Generator, *, add_noise: bool, n_simulations: int) -> RootInit:
        p = np.asarray(prior, dtype=np.float64)
        n, k = p.shape
        legal = p >= 0
        g = scale * rng.gumbel(size=(n, k)) if add_noise and scale != 0 else np.zeros((n, k))
        g = np.where(legal, g, 0.0)
        # Gumbel-top-k: the m largest g + logits, lowest index first on ties (stable sort)
        order = np.argsort(-np.where(legal, g + masked_logits(p), -np.inf), axis=1, kind="stable")
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(k)[None].repeat(n, axis=0), axis=1)
        m = np.minimum(m_max, legal.sum(axis=1))
        considered = legal & (rank < m[:, None])
        schedule = (
            np.stack([_schedule(int(mi), int(n_simulations)) for mi in m]) if n_simulations > 0 else np.zeros((n, 0), np.int64)
        )
        return RootInit(p, g, considered, schedule)

    def root(s: NodeStats, r: RootData) -> np.ndarray:
        done = r.call_visits.sum(axis=1)
        width = r.schedule.shape[1]
        if width:
            visit = r.schedule[np.arange(len(done)), np.minimum(done, width - 1)]
        else:  # waves run outside search(): halving has no schedule, take the least visited considered actions
            visit = np.where(r.considered, r.call_visits, np.iinfo(np.int64).max).min(axis=1)
        return gumbel_root_selection(
            prior=s.prior,
            q=s.q,
            child_visits=s.child_visits,
            raw_value=s.raw_value,
            gumbel=r.gumbel,
            considered=r.considered,
            considered_visit=visit,
            call_visits=r.call_visits,
            c_visit=cv,
            c_scale=cs,
        )

    def interior(s: NodeStats) -> np.ndarray:
        return gumbel_interior_selection(
            prior=s.prior, q=s.q, child_visits=s.child_visits, raw_value=s.raw_value, c_visit=cv, c_scale=cs
        )

    def summarize(s: NodeStats, r: RootData) -> tuple[np.ndarray, np.ndarray]:
        _, logits, _, sig = _transform(s.prior, s.q, s.child_visits, s.raw_value, cv, cs)
        top = np.where(r.considered, r.call_visits, -1).max(axis=1)
        score = score_considered(top, r.gumbel, logits, sig, r.call_visits)
        return policy_improvement(logits, sig), _masked_argmax(score, r.considered, r.gumbel + logits + sig)

    return Selection(root_init, root, interior, summarize, "gumbel")

"""The R2 search on the TSP at inference (``sb3-r2 solve --problem tsp --method r2``).

One instance is searched as several *variants* in lockstep, one tree each (one network call per simulation wave for
all of them), and the best tour of any variant is kept:

* **POMO's inference augmentation** (Kwon et al. 2020, "POMO: Policy Optimization with Multiple Optima for
  Reinforcement Learning", sec. 4): several start cities (the cities are relabelled so that the start is city 0,
  where every env tour begins) times the 8 symmetries of the unit square applied to the coordinates (the tour
  lengths are the same, the network's inputs are not).
* **Roll-outs at the leaves** (AlphaGo's ``V = (1 - lambda) v + lambda z``, Silver et al. 2016, through
  :func:`~sb3_r2.search.leaf_mixing.mixed_evaluator`): the leaf's partial tour completed by nearest neighbour and
  the completion improved by 2-opt with the partial tour held fixed (:class:`TSPRollout`).
* **Values against the instance's own reference**: every variant's instance carries, as the baseline of the env's
  ``nn_ratio`` reward, the length of its 2-opt tour (the ``2opt`` method's), and a finished tour is ranked against
  it (eq. 2 of the R2 paper with the threshold ``-1``: ``+1`` shorter than the 2-opt tour, ``-1`` longer). The
  training buffer's threshold ranks tours of different instances on one scale; at inference the question is only
  which tours of *this* instance beat a strong one, the same-instance self-competition of Pirnay et al. (2023).
* **The incumbent**: the best complete tour seen anywhere (the played one, the best terminal state of the tree,
  the best roll-out completion; Schadd et al. 2008), polished with 2-opt.

Every tour is mapped back to the instance's own labels, checked (a permutation from city 0) and its length
recomputed from the original coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sb3_r2.baselines.tsp import rotate_to_start
from sb3_r2.baselines.tsp.local_search import complete_nearest, polish, tour_cost, two_opt_inplace
from sb3_r2.common.ranked_reward import ranked_values
from sb3_r2.envs.tsp import TSPEnv
from sb3_r2.envs.tsp.env import make_instance, nearest_neighbour_tour
from sb3_r2.envs.tsp.tours import check_tour, tour_length
from sb3_r2.search.game_driver import play_games
from sb3_r2.search.leaf_mixing import check_mix

__all__ = [
    "N_SYMMETRIES",
    "SearchedTour",
    "TSPRollout",
    "reference_instance",
    "search_tour",
    "start_cities",
    "start_permutation",
    "symmetric_transforms",
    "tsp_rollout",
]

#: the symmetries of the unit square (the dihedral group of order 8)
N_SYMMETRIES = 8


def symmetric_transforms(coords: np.ndarray) -> list[np.ndarray]:
    """The instance in the unit square (translated, scaled by its larger side) under the 8 symmetries of the square,
    identity first: ``(x, y), (y, x), (1-x, y), (x, 1-y), (1-x, 1-y), (y, 1-x), (1-y, x), (1-y, 1-x)`` (Kwon et al.
    2020, table 1). Each is the same instance up to a scale: every tour's length is the original's over that scale.
    """
    c = np.asarray(coords, dtype=np.float64)
    lo = c.min(axis=0)
    scale = float((c.max(axis=0) - lo).max())
    u = (c - lo) / (scale if scale > 0 else 1.0)
    x, y = u[:, 0], u[:, 1]
    pairs = ((x, y), (y, x), (1 - x, y), (x, 1 - y), (1 - x, 1 - y), (y, 1 - x), (1 - y, x), (1 - y, 1 - x))
    return [np.stack(p, axis=1) for p in pairs]


def start_cities(n: int, k: int) -> np.ndarray:
    """``min(k, n)`` start cities spread over the labels, city 0 first (the instance's own start)."""
    k = max(1, min(int(k), int(n)))
    return np.unique(np.floor(np.arange(k) * (n / k)).astype(np.int64))


def start_permutation(n: int, start: int) -> np.ndarray:
    """The relabelling that makes ``start`` city 0: new city ``i`` is old city ``perm[i]`` (the others in order)."""
    rest = np.delete(np.arange(n, dtype=np.int64), start)
    return np.concatenate([[start], rest]).astype(np.int64)


def reference_instance(coords: np.ndarray) -> Any:
    """The env instance of ``coords`` whose ``nn_ratio`` baseline is its 2-opt tour's length (not nearest
    neighbour's): ``-1`` is then the return of the ``2opt`` method's tour."""
    inst = make_instance(coords)
    ref = polish(nearest_neighbour_tour(inst.dist), inst.dist)
    return replace(inst, nn_length=float(tour_cost(ref, inst.dist)))


class TSPRollout:
    """Roll-outs of :class:`~sb3_r2.envs.tsp.TSPState` leaves: nearest-neighbour completion, then (``improve``)
    2-opt of the completed part with the leaf's partial tour held fixed.

    Called as ``rollout(states, returns) -> final returns (n,)``, the env's terminal reward of each completion
    (``reward(instance, length)``) plus the return so far. The best completion of each instance (the shortest,
    the first on ties) is kept, keyed by the instance record (held, so the key stays unique): :meth:`best_for`.

    :param reward: ``(TSPInstance, length) -> terminal reward``, the env's.
    :param improve: 2-opt the completions.
    """

    def __init__(self, reward: Any, *, improve: bool = True) -> None:
        self.reward, self.improve = reward, bool(improve)
        self.best: dict[int, tuple[float, Any, np.ndarray]] = {}
        self.n_rollouts = 0

    def complete(self, state: Any) -> np.ndarray:
        """One completion of ``state``'s partial tour, ``(n,)`` int64 from city 0 (the partial tour its prefix)."""
        inst = state.inst
        tour = complete_nearest(state.tour, int(state.t), state.visited, inst.dist)
        if self.improve:
            two_opt_inplace(tour, inst.dist, int(state.t))
        return tour

    def __call__(self, states: list[Any], returns: np.ndarray) -> np.ndarray:
        final = np.empty(len(states))
        for k, st in enumerate(states):
            tour = self.complete(st)
            length = float(tour_cost(tour, st.inst.dist))
            final[k] = float(returns[k]) + float(self.reward(st.inst, length))
            key = id(st.inst)
            best = self.best.get(key)
            if best is None or best[1] is not st.inst or length < best[0]:
                self.best[key] = (length, st.inst, tour)
        self.n_rollouts += len(states)
        return final

    def best_for(self, inst: Any) -> tuple[float, np.ndarray] | None:
        """The shortest completion seen for the instance record ``inst``: ``(length, tour)``, or ``None``."""
        best = self.best.get(id(inst))
        if best is None or best[1] is not inst:
            return None
        return best[0], best[2]


def tsp_rollout(simulator: Any, *, improve: bool = True) -> TSPRollout:
    """:class:`TSPRollout` for the search's simulator, a :class:`~sb3_r2.envs.tsp.TSPEnv` (its reward).

    :raises ValueError: another env.
    """
    if not isinstance(simulator, TSPEnv):
        raise ValueError(f"the TSP roll-out needs a TSPEnv, got {type(simulator).__name__}")
    return TSPRollout(simulator._terminal_reward, improve=improve)


def _reference_value(returns: np.ndarray) -> np.ndarray:
    # eq. 2 against the variant's own 2-opt tour (return -1 under reference_instance's nn_ratio baseline)
    return ranked_values(returns, threshold=-1.0)


@dataclass
class SearchedTour:
    """The answer of :func:`search_tour`: ``tour`` (``(n,)`` int64 from city 0, the instance's labels) and its
    ``length`` (recomputed from the coordinates); ``played`` the lengths of the tours the variants' games played
    (before any incumbent or 2-opt), identity transform of city 0 first; ``source`` where the answer came from
    (``"played"``, ``"tree"`` or ``"rollout"``, before the 2-opt polish); ``variants`` the trees searched."""

    tour: np.ndarray
    length: float
    played: list[float]
    source: str
    variants: int
    extra: dict[str, Any] = field(default_factory=dict)


def search_tour(
    model: Any,
    coords: np.ndarray,
    *,
    n_simulations: int,
    n_starts: int = 1,
    n_transforms: int = N_SYMMETRIES,
    search: str | None = None,
    max_considered_actions: int | None = None,
    rollout_mix: float = 1.0,
    improve_rollouts: bool = True,
    polish_answer: bool = True,
) -> SearchedTour:
    """Search ``n_starts * n_transforms`` variants of the instance with the model's tree search, in lockstep.

    :param model: a TSP :class:`~sb3_r2.r2zero.R2Zero` (its network gives the priors and the values ``v``).
    :param coords: ``(n, 2)`` cities.
    :param n_simulations: simulations per move.
    :param n_starts: start cities (:func:`start_cities`).
    :param n_transforms: the first this many of :func:`symmetric_transforms` (1 to 8).
    :param search: ``"puct"`` or ``"gumbel"`` (``None``: the model's).
    :param max_considered_actions: Gumbel's root actions (``None``: the model's).
    :param rollout_mix: ``lambda`` of the leaf values; ``0``: the network's values alone (no roll-outs).
    :param improve_rollouts: 2-opt the roll-outs' completions.
    :param polish_answer: 2-opt every variant's incumbent before the best is kept.
    :raises ValueError: settings out of range (one line).
    """
    mix = check_mix(rollout_mix)
    if not 1 <= int(n_transforms) <= N_SYMMETRIES:
        raise ValueError(f"n_transforms must be in [1, {N_SYMMETRIES}], got {n_transforms!r}")
    if int(n_starts) < 1:
        raise ValueError(f"n_starts must be at least 1, got {n_starts!r}")
    coords = np.asarray(coords, dtype=np.float64)
    n = len(coords)
    perms, states = [], []
    for s in start_cities(n, n_starts):
        perm = start_permutation(n, int(s))
        for c in symmetric_transforms(coords[perm])[: int(n_transforms)]:
            perms.append(perm)
            states.append(TSPEnv.initial_state(reference_instance(c)))
    env = TSPEnv(n_cities=n, reward="nn_ratio")
    rollout = tsp_rollout(env, improve=improve_rollouts) if mix > 0 else None
    tree_search = model._make_search(
        env,
        len(states),
        search=search,
        max_considered_actions=max_considered_actions,
        terminal_value=_reference_value,
        track_incumbent=True,
        rollout=rollout,
        rollout_mix=mix,
    )
    games = play_games(tree_search, env, states, n_simulations=n_simulations).games

    best: tuple[float, np.ndarray, str] | None = None
    played = []
    for g in sorted(games, key=lambda g: g.game):
        inst, perm = states[g.game].inst, perms[g.game]
        cands = [(np.asarray(g.info["tour"], np.int64), "played")]
        if g.incumbent is not None:
            cands.append((np.asarray(g.incumbent[1].tour, np.int64), "tree"))
        found = rollout.best_for(inst) if rollout is not None else None
        if found is not None:
            cands.append((np.asarray(found[1], np.int64), "rollout"))
        # the variant's best candidate by its own distances (a scale of the instance's), then polished
        local, source = min(cands, key=lambda cs: tour_cost(cs[0], inst.dist))
        if polish_answer:
            local = polish(local, inst.dist)
        tour = rotate_to_start(perm[local])
        errors = check_tour(tour, n)
        if errors:  # a bug, never an answer
            raise RuntimeError(f"the TSP search produced no valid tour: {errors[0]}")
        length = tour_length(coords, tour)
        played.append(tour_length(coords, rotate_to_start(perm[np.asarray(g.info["tour"], np.int64)])))
        if best is None or length < best[0]:
            best = (length, tour, source)
    assert best is not None
    extra = {"rollouts": rollout.n_rollouts if rollout is not None else 0}
    return SearchedTour(best[1], best[0], played, best[2], len(states), extra)

"""The Euclidean travelling salesman problem as a gymnasium environment, ``TSP-v0``.

The R2 paper's future work ("we will consider other optimization problems such as the Traveling Salesman
Problem", Laterre et al. 2018, sec. 6). The tour starts at city 0; an action picks the next unvisited city; the
episode ends when the last city is picked (the edge back to city 0 closes the tour). The reward is 0 until then,
and minus the tour length at the end (``reward="nn_ratio"``: minus the length divided by the nearest-neighbour
tour's, which ranks the tours of one instance the same and makes returns of different instances comparable).
The observation is a candidate set, as in the bin-packing envs: one row per city (:mod:`sb3_r2.envs.tsp.features`),
so :class:`~sb3_r2.r2zero.policies.SetPolicy` reads it unchanged.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_r2.envs.binpack import MaskedDiscrete
from sb3_r2.envs.state import action_index, instance_index
from sb3_r2.envs.tsp.features import ACTION_FEATURES, CITY_FEATURES, FEATURE_BOUND, city_features
from sb3_r2.envs.tsp.instances import TSPInstanceSet, load_tsp_instances
from sb3_r2.envs.tsp.state import TSPInstance, TSPState, _is_int, check_state
from sb3_r2.envs.tsp.tours import MAX_CITIES, MIN_CITIES, check_coords, distance_matrix, generate_coords

__all__ = ["REWARDS", "TSPEnv", "make_instance", "nearest_neighbour_tour"]

#: the terminal rewards ``TSPEnv(reward=...)`` offers
REWARDS = ("length", "nn_ratio")


def nearest_neighbour_tour(dist: Any) -> np.ndarray:
    """The nearest-neighbour tour from city 0 (ties: the lowest index), ``(n,)`` int64.

    :param dist: an ``(n, n)`` distance matrix, or anything whose ``dist[i]`` is row ``i`` and ``len`` is ``n``
        (:class:`~sb3_r2.envs.tsp.tours.CoordinateDistances`).
    """
    n = len(dist)
    tour = np.zeros(n, np.int64)
    free = np.ones(n, bool)
    free[0] = False
    cur = 0
    for k in range(1, n):
        row = np.where(free, dist[cur], np.inf)
        cur = int(np.argmin(row))
        tour[k] = cur
        free[cur] = False
    return tour


def make_instance(coords: np.ndarray, instance_id: str | None = None) -> TSPInstance:
    """The per-episode constants of an instance (:class:`~sb3_r2.envs.tsp.state.TSPInstance`)."""
    coords = np.array(coords, dtype=np.float64)
    lo = coords.min(axis=0)
    scale = float((coords.max(axis=0) - lo).max())
    unit = (coords - lo) / (scale if scale > 0 else 1.0)
    dist = distance_matrix(coords)
    nn = nearest_neighbour_tour(dist)
    nn_length = float(dist[nn, np.roll(nn, -1)].sum())
    for a in (coords, unit, dist):
        a.setflags(write=False)
    return TSPInstance(coords, unit, dist, distance_matrix(unit), nn_length, instance_id)


class TSPEnv(gym.Env):
    """Build a shortest closed tour through all cities, one city per move, from city 0.

    :param n_cities: cities per generated instance, 3 to :data:`~sb3_r2.envs.tsp.tours.MAX_CITIES` (the action
        space's size ``K``; with ``instances`` the largest instance's count).
    :param instances: cycle through these instead of generating: a
        :class:`~sb3_r2.envs.tsp.instances.TSPInstanceSet`, a path to a TSP instances file, or a list of
        ``(n_i, 2)`` coordinate arrays. ``reset(options={"instance": k})`` picks one;
        ``reset(options={"coords": array})`` plays any instance of at most ``n_cities`` cities.
    :param reward: ``"length"`` (minus the tour length) or ``"nn_ratio"`` (minus the length over the
        nearest-neighbour tour's length).
    :param render_mode: ``"ansi"`` or ``"rgb_array"`` (a fixed ``256 x 256`` frame).

    Observation: ``actions (K, F)`` float32 (:data:`~sb3_r2.envs.tsp.features.ACTION_FEATURES`), ``action_mask (K,)``
    (the unvisited cities) and ``item_features (K, 5)`` (:data:`~sb3_r2.envs.tsp.features.CITY_FEATURES`).
    Terminal ``info``: ``tour`` (a list starting at 0) and ``length``.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        n_cities: int = 20,
        instances: TSPInstanceSet | str | os.PathLike | list | None = None,
        reward: str = "length",
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        self.render_mode, self.reward = render_mode, reward
        self._instances: TSPInstanceSet | None = None
        if instances is not None:
            if isinstance(instances, (str, os.PathLike)):
                instances = load_tsp_instances(instances)
            elif not isinstance(instances, TSPInstanceSet):
                try:
                    raw = list(instances)
                except TypeError:
                    what = type(instances).__name__
                    raise TypeError(f"instances must be a TSPInstanceSet, a path or a coordinates list, got {what}") from None
                instances = TSPInstanceSet([check_coords(x, f"instances[{k}]") for k, x in enumerate(raw)])
            if len(instances) == 0:
                raise ValueError("instances is empty: give at least one instance")
            n_cities = instances.max_cities
            self._instances = instances
        elif not _is_int(n_cities) or n_cities < MIN_CITIES:
            raise ValueError(f"n_cities must be an integer >= {MIN_CITIES}, got {n_cities!r}")
        if n_cities > MAX_CITIES:  # before any table is built; a TSPInstanceSet built in code is not checked as a file is
            what = "instances hold" if instances is not None else "n_cities is"
            raise ValueError(f"{what} {n_cities} cities, above the largest supported count, {MAX_CITIES}")
        self.n_cities = int(n_cities)
        k = self.n_cities
        b = FEATURE_BOUND
        self.observation_space = spaces.Dict(
            {
                "item_features": spaces.Box(-b, b, (k, len(CITY_FEATURES)), np.float32),
                "actions": spaces.Box(-b, b, (k, len(ACTION_FEATURES)), np.float32),
                "action_mask": spaces.Box(0, 1, (k,), np.bool_),
            }
        )
        self.action_space = MaskedDiscrete(k, self.action_masks)
        self._next_instance = 0
        self._s: TSPState | None = None
        self._checked: dict[int, TSPInstance] = {}

    # ------------------------------------------------------------------ episode set-up
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(map(str, set(options) - {"coords", "instance"}))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}: this env takes 'coords' and 'instance'")
        iid = None
        if "coords" in options:
            coords = check_coords(options["coords"], "options['coords']")
            if len(coords) > self.n_cities:
                raise ValueError(f"options['coords'] has {len(coords)} cities, the environment holds at most {self.n_cities}")
        elif self._instances is not None:
            k = instance_index(options, len(self._instances), self._next_instance)
            self._next_instance = k + 1
            coords, iid = self._instances.coords[k], self._instances.ids[k]
        elif "instance" in options:
            raise ValueError("options['instance'] needs an environment built with instances=...")
        else:
            coords = generate_coords(self.n_cities, self.np_random)
        self._s = self.initial_state(make_instance(coords, iid))
        info: dict[str, Any] = {}
        if iid is not None:
            info["instance_id"] = iid
        return self.observe(), info

    @staticmethod
    def initial_state(inst: TSPInstance) -> TSPState:
        """The state at the start of an episode of ``inst``: the tour holds city 0."""
        n = len(inst.coords)
        visited = np.zeros(n, bool)
        visited[0] = True
        tour = np.full(n, -1, np.int64)
        tour[0] = 0
        return TSPState(inst, visited, tour, 1, 0.0)

    # ------------------------------------------------------------------ search protocol
    def get_state(self) -> TSPState:
        """Snapshot of the current episode (O(1): states are immutable and hold their instance)."""
        if self._s is None:
            raise RuntimeError("call reset() before get_state()")
        return self._s

    def set_state(self, state: TSPState) -> None:
        """Restore a snapshot from :meth:`get_state` of this or any ``TSPEnv`` with at least as many cities.

        :raises TypeError: not a :class:`~sb3_r2.envs.tsp.state.TSPState`.
        :raises ValueError: more cities than ``n_cities``, or inconsistent arrays.
        """
        check_state(state, self.n_cities, self._checked)
        self._s = state

    def random_playout(self, state: TSPState, rng: np.random.Generator) -> float:
        """Uniformly random legal moves from ``state`` to the end (``rng.integers(n_legal)`` per move, the legal
        cities in index order, as stepping would draw them); returns the reward still to come."""
        check_state(state, self.n_cities, self._checked)
        inst, n = state.inst, len(state.inst.coords)
        if state.t >= n:
            return 0.0
        free = np.flatnonzero(~state.visited).tolist()
        cur, length = int(state.tour[state.t - 1]), state.length
        while free:
            nxt = free.pop(int(rng.integers(len(free))))
            length += inst.dist[cur, nxt]
            cur = nxt
        return self._terminal_reward(inst, length + inst.dist[cur, 0])

    # ------------------------------------------------------------------ MDP
    def _terminal_reward(self, inst: TSPInstance, length: float) -> float:
        return float(-length / inst.nn_length) if self.reward == "nn_ratio" and inst.nn_length > 0 else float(-length)

    def action_masks(self) -> np.ndarray:
        """Legal actions (the unvisited cities), shape ``(K,)`` bool."""
        mask = np.zeros(self.n_cities, dtype=bool)
        if self._s is not None:
            mask[: len(self._s.visited)] = ~self._s.visited
        return mask

    def observe(self) -> dict[str, np.ndarray]:
        """Observation of the current state (what ``reset``/``step`` return)."""
        s = self._s
        if s is None:
            raise RuntimeError("call reset() before observe()")
        actions, cities = city_features(s.inst.unit, s.inst.unit_dist, s.visited, int(s.tour[s.t - 1]), self.n_cities)
        return {"item_features": cities, "actions": actions, "action_mask": self.action_masks()}

    def step(self, action: Any):
        s = self._s
        if s is None:
            raise RuntimeError("call reset() before step()")
        a = action_index(action, "city index")
        n = len(s.visited)
        if s.t >= n:
            raise ValueError("the episode is over (the tour is closed); call reset()")
        if not 0 <= a < self.n_cities:
            raise ValueError(f"action {a} is out of range [0, {self.n_cities})")
        if a >= n or s.visited[a]:
            raise ValueError(f"action {a} is masked out: city {a} is {'visited' if a < n else 'not in this instance'}")
        d = s.inst.dist
        visited = s.visited.copy()
        visited[a] = True
        tour = s.tour.copy()
        tour[s.t] = a
        length = s.length + float(d[s.tour[s.t - 1], a])
        t = s.t + 1
        terminated = t == n
        if terminated:
            length += float(d[a, 0])
        self._s = TSPState(s.inst, visited, tour, t, length)
        reward, info = 0.0, {}
        if terminated:
            info = self.episode_summary()
            reward = info["reward"]
        return self.observe(), reward, terminated, False, info

    # ------------------------------------------------------------------ results
    def episode_summary(self) -> dict[str, Any]:
        """Terminal ``info``: ``tour``, ``length`` (recomputed from the coordinates), ``reward``."""
        from sb3_r2.envs.tsp.tours import tour_length

        s = self.get_state()
        length = tour_length(s.inst.coords, s.tour)
        out: dict[str, Any] = {"tour": s.tour.tolist(), "length": length, "reward": self._terminal_reward(s.inst, length)}
        if s.inst.instance_id is not None:
            out["instance_id"] = s.inst.instance_id
        return out

    @property
    def coords(self) -> np.ndarray:
        """Cities of the current episode, ``(n, 2)``."""
        return self.get_state().inst.coords

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='ansi' or 'rgb_array'")
            return None
        from sb3_r2.envs.tsp.render import render_tsp_ansi, render_tsp_rgb

        s = self.get_state()
        tour = s.tour[: s.t]
        closed = s.t == len(s.visited)
        if self.render_mode == "ansi":
            return render_tsp_ansi(s.inst.unit, tour, s.length, closed)
        return render_tsp_rgb(s.inst.unit, tour, closed)

"""The single-bin packing MDP of the R2 paper (sec. 3.2) as gymnasium environments.

``BinPack2D-v0`` / ``BinPack3D-v0``. The state holds every item and its placement; an action picks one
feasible placement (item, orientation, position) from a candidate set (see :mod:`sb3_r2.envs.geometry`
for the rule). The reward is 0 until the last item is placed, then ``C*/C`` (eq. 1).
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_r2.envs.binpack_setup import MAX_CANDIDATES, as_instance_set, default_max_candidates, default_side
from sb3_r2.envs.generator import check_generator, draw_instance
from sb3_r2.envs.geometry import (
    MAX_ITEM_SIDE,
    bin_cost,
    candidate_placements,
    check_item_sides,
    from_internal,
    ideal_cost,
    item_volumes,
    observation_features,
    orientations,
    to_internal,
    total_volume,
)
from sb3_r2.envs.instances import InstanceSet, parse_items
from sb3_r2.envs.spaces import MaskedDiscrete
from sb3_r2.envs.state import (
    BinPackState,
    StateChecks,
    _Instance,
    _is_int,
    action_index,
    check_packing_range,
    instance_index,
)

__all__ = [
    "ILLEGAL_ACTIONS",
    "MAX_CANDIDATES",
    "MAX_ITEM_SIDE",
    "BinPack2DEnv",
    "BinPack3DEnv",
    "BinPackEnv",
    "BinPackState",
    "MaskedDiscrete",
    "default_max_candidates",
    "default_side",
]

#: values of ``illegal_action``
ILLEGAL_ACTIONS = ("raise", "penalty", "remap")


class _IllegalMove(ValueError):
    """A masked-out or out-of-range action: what ``illegal_action="penalty"`` turns into the end of the episode
    (and ``"remap"`` into a legal candidate)."""


class BinPackEnv(StateChecks, gym.Env):
    """Pack all items into one bin of minimal surface (2D: perimeter) from the origin.

    :param dim: 2 or 3. Gravity is along the last axis (y in 2D, z in 3D).
    :param n_items: items per generated instance (ignored when ``instances`` is given).
    :param side: side of the square/cube that generated instances are cut from (appendix A); ``n_items``
        must be at most ``side**dim``. :meth:`sized_for` picks a large enough side.
    :param generator: the family of generated instances (:mod:`sb3_r2.envs.generator`): ``"cut"`` (default, appendix
        A, from ``side``), ``"uniform"`` (every edge uniform in ``[edge_min, edge_max]``, no perfect packing known;
        ``side`` unused) or ``"mixed"`` (each reset draws one of the two with probability 1/2). Ignored, as
        ``n_items`` is, when ``instances`` is given.
    :param edge_min: least item edge of ``"uniform"``/``"mixed"`` (at least 1).
    :param edge_max: largest item edge of ``"uniform"``/``"mixed"`` (at least ``edge_min``, at most
        :data:`~sb3_r2.envs.geometry.MAX_ITEM_SIDE`).
    :param instances: cycle through these instead of generating: an :class:`InstanceSet`, a path to an
        instances file, or a list of ``(N_i, dim)`` item arrays. ``reset(options={"instance": k})`` picks
        one; ``reset(options={"items": array})`` plays any item list of at most ``n_items`` items.
    :param support: require centre-of-gravity support (sec. 3.1).
    :param max_candidates: size ``K`` of the action space (at most :data:`MAX_CANDIDATES`); when a state has
        more candidates, the ``K`` whose move gives the smallest bin cost are kept (ties: generation order).
        Default :func:`default_max_candidates`.
    :param render_mode: ``"ansi"`` or ``"rgb_array"``. Every ``rgb_array`` frame of the env has one shape
        (:func:`~sb3_r2.envs.render.env_canvas`), so video recorders (``RecordVideo``, ``VecVideoRecorder``) accept it.

    :param illegal_action: what a masked-out or out-of-range action does: ``"raise"`` (default) a ``ValueError``;
        ``"penalty"`` ends the episode (``terminated``) with reward 0 and ``info["illegal_action"] = True``, for
        tools that pass no action mask (e.g. rl-baselines3-zoo's evaluation of a mask-unaware algorithm);
        ``"remap"`` plays legal candidate ``a mod n`` instead of an illegal index ``a`` (``n`` legal candidates),
        with ``info["illegal_action"] = True`` and ``info["played_action"] = a mod n``: every episode packs all
        items, so a mask-unaware algorithm (plain PPO, DQN) sees full games and rewards ``C*/C``, but the move
        played is not the one it chose, so its policy learns a distorted action space (use a masked algorithm
        to learn the env itself).

    Item sides may be at most :data:`~sb3_r2.envs.geometry.MAX_ITEM_SIDE`. Every bad argument raises a
    ``ValueError`` or ``TypeError`` at once.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dim: int = 3,
        n_items: int = 10,
        side: int = 10,
        instances: InstanceSet | str | os.PathLike | list | None = None,
        support: bool = True,
        max_candidates: int | None = None,
        render_mode: str | None = None,
        illegal_action: str = "raise",
        generator: str = "cut",
        edge_min: int | None = None,
        edge_max: int | None = None,
    ) -> None:
        if not _is_int(dim) or dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        dim = int(dim)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if illegal_action not in ILLEGAL_ACTIONS:
            raise ValueError(f"illegal_action must be one of {', '.join(map(repr, ILLEGAL_ACTIONS))}, got {illegal_action!r}")
        self.illegal_action = illegal_action
        self._ended_illegally = False
        if not isinstance(support, (bool, np.bool_)):
            raise TypeError(f"support must be True or False, got {support!r}")
        self.dim = dim
        self.support = bool(support)
        self.render_mode = render_mode
        self._instances: InstanceSet | None = None
        if instances is not None:
            instances = as_instance_set(instances, dim)
            n_items = instances.max_items
            self._instances = instances
        elif not _is_int(n_items) or n_items < 1:
            raise ValueError(f"n_items must be a positive integer, got {n_items!r}")
        if not _is_int(side) or side < 1:
            raise ValueError(f"side must be a positive integer, got {side!r}")
        if instances is None and generator != "uniform" and n_items > side**dim:
            raise ValueError(
                f"n_items must be at most side**dim = {side**dim}: {n_items} items cannot be cut from a side-{side} "
                f"{'square' if dim == 2 else 'cube'} (BinPackEnv.sized_for picks the side)"
            )
        if not isinstance(generator, str):
            raise TypeError(f"generator must be a string, got {generator!r}")
        # checked with instances too: a bad keyword is a mistake whatever the env plays
        self._generator = check_generator(generator, dim, int(n_items) if instances is None else 1, side, edge_min, edge_max)
        self.generator, self.edge_min, self.edge_max = generator, edge_min, edge_max
        self.side = int(side)
        self.n_items = int(n_items)
        if max_candidates is None:
            max_candidates = default_max_candidates(dim, self.n_items)
        elif not _is_int(max_candidates) or not 1 <= max_candidates <= MAX_CANDIDATES:
            raise ValueError(f"max_candidates must be an integer in [1, {MAX_CANDIDATES}], got {max_candidates!r}")
        self.max_candidates = int(max_candidates)
        self._axes = [0, 1, 2] if dim == 3 else [0, 2]
        self.item_features = 3 * dim + 2
        self.action_features = 3 * dim + 4
        k, n = self.max_candidates, self.n_items
        self.observation_space = spaces.Dict(
            {
                # not "items": SB3's CombinedExtractor keeps one module per key in an nn.ModuleDict, whose
                # .items() method that key would shadow, so "MultiInputPolicy" would fail to build
                "item_features": spaces.Box(0.0, np.inf, (n, self.item_features), np.float32),
                "actions": spaces.Box(0.0, np.inf, (k, self.action_features), np.float32),
                "action_mask": spaces.Box(0, 1, (k,), np.bool_),
            }
        )
        self.action_space = MaskedDiscrete(k, self.action_masks)
        self._next_instance = 0
        self._canvas: np.ndarray | None = None  # of the rgb_array frames, made at the first one
        self._s: BinPackState | None = None
        # instances already checked by set_state, by id; holding them keeps their ids from being reused
        self._checked: dict[int, _Instance] = {}

    @classmethod
    def sized_for(cls, dim: int, n_items: int, **kwargs: Any) -> BinPackEnv:
        """An env for instances of up to ``n_items`` items of any sides, as the solvers need: ``side`` (which only
        generated instances use) is :func:`default_side`, so that any item count is accepted.

        :param kwargs: the other arguments of :class:`BinPackEnv`.
        """
        if not _is_int(n_items) or n_items < 1:
            raise ValueError(f"n_items must be a positive integer, got {n_items!r}")
        return cls(dim=dim, n_items=n_items, side=default_side(dim, n_items), **kwargs)

    # ------------------------------------------------------------------ episode set-up
    def _make_instance(self, items: np.ndarray, instance_id: str | None) -> _Instance:
        items = np.asarray(items, dtype=np.int64)
        o_size, o_item = [], []
        for i, it in enumerate(items):
            for o in orientations(it):
                o_size.append(to_internal(o, self.dim, 1))
                o_item.append(i)
        keys = [tuple(sorted(it.tolist())) for it in items]
        first: dict[tuple, int] = {}
        cls = np.array([first.setdefault(key, len(first)) for key in keys], dtype=np.int64)
        vol = item_volumes(items)  # float64: the int64 product overflows from sides of about 2.1e6 in 3D
        total = total_volume(items)  # exact, so that a perfect square/cube scores exactly 1.0
        return _Instance(
            items=items,
            dims_sorted=-np.sort(-items, axis=1).astype(np.float64),
            o_size=np.array(o_size, dtype=np.int64),
            o_item=np.array(o_item, dtype=np.int64),
            cls=cls,
            volumes=vol,
            total_volume=float(total),
            ideal_cost=ideal_cost(total, self.dim),
            scale=float(total) ** (1.0 / self.dim),
            instance_id=instance_id,
            support=self.support,
            max_candidates=self.max_candidates,
        )

    def _cost(self, ext3: np.ndarray) -> np.ndarray:
        return bin_cost(ext3[..., self._axes])

    def _with_candidates(self, inst: _Instance, placed, pos, size, order, t, extents, placed_volume) -> BinPackState:
        n = len(inst.items)
        if t >= n:
            empty = np.zeros((0, 3), np.int64)
            return BinPackState(
                inst, placed, pos, size, order, t, extents, placed_volume, np.zeros(0, np.int64), empty, empty, 0
            )
        rows, cpos, ext, m = self._candidates(inst, placed, pos, size, extents)
        return BinPackState(inst, placed, pos, size, order, t, extents, placed_volume, rows, cpos, ext, m)

    def _candidates(self, inst: _Instance, placed, pos, size, extents) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The legal moves (at most ``K``): orientation rows, positions, extents after each, and the count before pruning."""
        rows, cpos = candidate_placements(
            pos, size, placed, inst.o_size, inst.o_item, inst.cls, support=self.support, flat=self.dim == 2
        )
        ext = np.maximum(extents, cpos + inst.o_size[rows])
        m = len(rows)
        if m > self.max_candidates:
            # keep the K cheapest moves; a stable sort makes ties follow generation order
            keep = np.sort(np.argsort(self._cost(ext), kind="stable")[: self.max_candidates])
            rows, cpos, ext = rows[keep], cpos[keep], ext[keep]
        return rows, cpos, ext, m

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        instance_id = None
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(map(str, set(options) - {"items", "instance"}))
        if unknown:  # a misspelt key would otherwise play a generated instance without a word
            raise ValueError(f"unknown reset option(s) {unknown}: this env takes 'items' and 'instance'")
        if "items" in options:
            items = parse_items(np.asarray(options["items"]).tolist(), self.dim, where="options['items']")
            check_item_sides(items, "options['items']")
            if len(items) > self.n_items:
                raise ValueError(f"options['items'] has {len(items)} items, the environment holds at most {self.n_items}")
        elif self._instances is not None:
            k = instance_index(options, len(self._instances), self._next_instance)
            self._next_instance = k + 1
            items, instance_id = self._instances.items[k], self._instances.ids[k]
        elif "instance" in options:
            raise ValueError("options['instance'] needs an environment built with instances=...")
        else:
            items = draw_instance(self._generator, self.dim, self.n_items, self.np_random)
        inst = self._make_instance(items, instance_id)
        n = len(items)
        self._ended_illegally = False
        self._s = self._with_candidates(
            inst,
            np.zeros(n, bool),
            np.zeros((n, 3), np.int64),
            np.zeros((n, 3), np.int64),
            np.full(n, -1, np.int64),
            0,
            np.zeros(3, np.int64),
            0.0,
        )
        info = {"n_candidates": len(self._s.cand_row)}
        if instance_id is not None:
            info["instance_id"] = instance_id
        return self.observe(), info

    # ------------------------------------------------------------------ search protocol
    def get_state(self) -> BinPackState:
        """Snapshot of the current episode (O(1): states are immutable)."""
        if self._s is None:
            raise RuntimeError("call reset() before get_state()")
        return self._s

    def set_state(self, state: BinPackState) -> None:
        """Restore a snapshot from :meth:`get_state` (of this or any env of the same configuration).

        :raises TypeError: not a :class:`BinPackState`.
        :raises ValueError: a state of another configuration (dimension, more items than ``n_items``,
            support, ``max_candidates``) or with inconsistent arrays.
        """
        self._check_state(state)
        self._s = state
        self._ended_illegally = False

    def random_playout(self, state: BinPackState, rng: np.random.Generator) -> float:
        """Play uniformly random legal moves from ``state`` to the end and return the reward still to come.

        The plain MCTS roll-out (:func:`sb3_r2.search.mcts.random_rollout_evaluator` uses it when present):
        the same moves, the same draws (``rng.integers(n_legal)`` per move) and the same reward as stepping
        a copy of the env, without building states and observations that a roll-out never looks at. The
        env's own state is left unchanged.
        """
        self._check_state(state)
        inst, n = state.inst, len(state.inst.items)
        if state.t >= n:
            return 0.0
        placed, pos, size = state.placed.copy(), state.pos.copy(), state.size.copy()
        rows, cpos, ext, extents = state.cand_row, state.cand_pos, state.cand_ext, state.extents
        for t in range(state.t, n):
            a = int(rng.integers(len(rows)))
            row = rows[a]
            it = inst.o_item[row]
            placed[it], pos[it], size[it], extents = True, cpos[a], inst.o_size[row], ext[a]
            if t + 1 < n:
                rows, cpos, ext, _ = self._candidates(inst, placed, pos, size, extents)
        check_packing_range(pos, size, inst.items, extents)
        return float(inst.ideal_cost / float(self._cost(extents)))

    # ------------------------------------------------------------------ MDP
    def action_masks(self) -> np.ndarray:
        """Legal actions, shape ``(K,)`` bool (sb3-contrib's MaskablePPO calls this)."""
        mask = np.zeros(self.max_candidates, dtype=bool)
        if self._s is not None:
            mask[: len(self._s.cand_row)] = True
        return mask

    def observe(self) -> dict[str, np.ndarray]:
        """Observation of the current state (what ``reset``/``step`` return)."""
        s = self._s
        if s is None:
            raise RuntimeError("call reset() before observe()")
        inst = s.inst
        items, actions = observation_features(
            inst.dims_sorted,
            s.placed,
            s.pos,
            s.size,
            s.cand_row,
            s.cand_pos,
            s.cand_ext,
            inst.o_size,
            inst.o_item,
            inst.volumes,
            placed_volume=s.placed_volume,
            t=s.t,
            total_volume=inst.total_volume,
            scale=inst.scale,
            dim=self.dim,
            n_slots=self.n_items,
            k_slots=self.max_candidates,
        )
        return {"item_features": items, "actions": actions, "action_mask": self.action_masks()}

    def _check_action(self, action: Any) -> int:
        s = self._s
        if s is None:
            raise RuntimeError("call reset() before step()")
        a = action_index(action)
        if s.t >= len(s.inst.items) or self._ended_illegally:
            why = "an illegal action ended it" if self._ended_illegally else "all items placed"
            raise ValueError(f"the episode is over ({why}); call reset()")
        if not 0 <= a < self.max_candidates:
            raise _IllegalMove(f"action {a} is out of range [0, {self.max_candidates})")
        if a >= len(s.cand_row):
            raise _IllegalMove(f"action {a} is masked out: this state has {len(s.cand_row)} legal placements")
        return a

    def step(self, action: Any):
        remapped = False
        try:
            a = self._check_action(action)
        except _IllegalMove:
            if self.illegal_action == "raise":
                raise
            n_legal = len(self.get_state().cand_row)
            if self.illegal_action == "penalty":
                self._ended_illegally = True
                info = {"n_candidates": n_legal, "illegal_action": True, "is_success": False}
                return self.observe(), 0.0, True, False, info
            # modulo spreads the K - n illegal indices evenly over the n legal candidates
            a, remapped = action_index(action) % n_legal, True
        s = self._s
        assert s is not None
        inst = s.inst
        row = s.cand_row[a]
        it = int(inst.o_item[row])
        if s.placed[it]:  # only a forged state's candidate can name a placed item
            raise ValueError(f"state: candidate {a} places item {it}, which is placed already")
        placed = s.placed.copy()
        placed[it] = True
        pos = s.pos.copy()
        pos[it] = s.cand_pos[a]
        size = s.size.copy()
        size[it] = inst.o_size[row]
        order = s.order.copy()
        order[it] = s.t
        self._s = self._with_candidates(
            inst, placed, pos, size, order, s.t + 1, s.cand_ext[a], s.placed_volume + float(inst.volumes[it])
        )
        terminated = self._s.t == len(inst.items)
        info: dict[str, Any] = {"n_candidates": len(self._s.cand_row)}
        if remapped:
            info.update(illegal_action=True, played_action=a)
        reward = 0.0
        if terminated:
            info.update(self.episode_summary())
            reward = info["reward"]
        return self.observe(), reward, terminated, False, info

    # ------------------------------------------------------------------ results
    def packing(self) -> tuple[np.ndarray, np.ndarray]:
        """``(positions, sizes)`` of the current state in the env's dimension, shape ``(n, dim)`` each."""
        s = self.get_state()
        return from_internal(s.pos, self.dim).copy(), from_internal(s.size, self.dim).copy()

    def episode_summary(self) -> dict[str, Any]:
        """Terminal ``info``: ``placements``, ``cost``, ``ideal_cost``, ``reward`` and ``is_success``."""
        s = self.get_state()
        check_packing_range(s.pos, s.size, s.inst.items)
        pos, size = self.packing()
        # from the placements themselves, not the state's running extents: C*/C of what is actually packed
        cost = float(self._cost((s.pos + s.size).max(axis=0)))
        reward = float(s.inst.ideal_cost / cost)
        placements = [{"item": i, "position": pos[i].tolist(), "size": size[i].tolist()} for i in np.argsort(s.order)]
        out: dict[str, Any] = {
            "placements": placements,
            "cost": cost,
            "ideal_cost": float(s.inst.ideal_cost),
            "reward": reward,
            "is_success": bool(abs(reward - 1.0) < 1e-9),
        }
        if s.inst.instance_id is not None:
            out["instance_id"] = s.inst.instance_id
        return out

    def candidates(self) -> list[dict[str, Any]]:
        """Legal placements of the current state as ``{"item", "position", "size"}`` dicts (index = action)."""
        s = self.get_state()
        pos = from_internal(s.cand_pos, self.dim)
        size = from_internal(s.inst.o_size[s.cand_row], self.dim)
        items = s.inst.o_item[s.cand_row]
        return [{"item": int(items[a]), "position": pos[a].tolist(), "size": size[a].tolist()} for a in range(len(items))]

    @property
    def items(self) -> np.ndarray:
        """Items of the current episode, shape ``(n, dim)``."""
        return self.get_state().inst.items

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='ansi' or 'rgb_array'")
            return None
        from sb3_r2.envs.render import env_canvas, render_ansi, render_rgb

        pos, size = self.packing()
        placed = self.get_state().placed
        if self.render_mode == "ansi":
            return render_ansi(pos[placed], size[placed], np.flatnonzero(placed))
        # one canvas for every frame, across episodes too, as video recorders need
        if self._canvas is None:
            self._canvas = env_canvas(self.dim, self._ideal_side(), None if self._instances is None else self._instances.items)
        return render_rgb(pos[placed], size[placed], np.flatnonzero(placed), extent=self._canvas)

    def _ideal_side(self) -> int:
        """The largest ideal side of a generated instance: ``side`` for cut ones, the side of the square/cube of
        ``n_items`` items of edge ``edge_max`` for uniform ones."""
        side = self.side if self.generator != "uniform" else 1
        if self.generator != "cut":
            side = max(side, int(np.ceil((self.n_items * float(self.edge_max) ** self.dim) ** (1.0 / self.dim))))
        return side


class BinPack2DEnv(BinPackEnv):
    """``BinPack2D-v0``: :class:`BinPackEnv` with ``dim=2``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(dim=2, **kwargs)


class BinPack3DEnv(BinPackEnv):
    """``BinPack3D-v0``: :class:`BinPackEnv` with ``dim=3``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(dim=3, **kwargs)

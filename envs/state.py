"""The states of :class:`~sb3_r2.envs.binpack.BinPackEnv` and their validation.

:class:`BinPackState` is the immutable episode snapshot of the search protocol (:mod:`sb3_r2.common.protocol`),
``_Instance`` the per-episode constants its states share, and :class:`StateChecks` (mixed into the env) checks a
state handed to ``set_state`` before the compiled kernels read it: O(1) per state, the instance's tables once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

__all__ = ["BinPackState", "StateChecks"]


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def action_index(action: Any, what: str = "index") -> int:
    """``action`` as an ``int``: an integer, or anything ``int()`` takes that equals its ``int`` (``3.0``, a numpy
    scalar or one-element array); otherwise a one-line ``ValueError`` naming ``what`` the action indexes. Shared by
    the bin-packing and TSP envs' ``step``. A bool is not an index (``True`` would silently be action 1)."""
    if isinstance(action, (bool, np.bool_)) or (isinstance(action, np.ndarray) and action.dtype == np.bool_):
        raise ValueError(f"action must be an integer {what}, got {action!r}")
    try:
        a = int(action)
        ok = a == action
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"action must be an integer {what}, got {action!r}")
    return a


def instance_index(options: dict[str, Any], count: int, cursor: int) -> int:
    """The index, in an env's instance set of ``count``, of the instance a ``reset`` plays: ``options["instance"]``
    (checked), else the next in turn after ``cursor``. Shared by the bin-packing and TSP envs."""
    if "instance" not in options:
        return cursor % count
    k = options["instance"]
    if not _is_int(k) or not 0 <= k < count:
        raise ValueError(f"options['instance'] must be an integer in [0, {count}), got {k!r}")
    return int(k)


@dataclass(frozen=True)
class _Instance:
    """Per-episode constants, shared by reference between states (never mutated)."""

    items: np.ndarray  # (n, dim) as given
    dims_sorted: np.ndarray  # (n, dim) float64, decreasing
    o_size: np.ndarray  # (R, 3) internal sizes of every distinct rotation of every item
    o_item: np.ndarray  # (R,)
    cls: np.ndarray  # (n,) shape class
    volumes: np.ndarray  # (n,)
    total_volume: float
    ideal_cost: float
    scale: float  # side of the ideal square/cube; features are divided by it
    instance_id: str | None
    # the configuration of the env that made it: its states are valid only in an env with the same
    support: bool
    max_candidates: int


class BinPackState(NamedTuple):
    """Immutable snapshot of an episode (the search protocol's state; see :mod:`sb3_r2.common.protocol`).

    Arrays are never written after creation, so ``get_state``/``set_state`` are O(1) and a state can be
    kept in a search tree as is. Coordinates are internal 3D (see :mod:`sb3_r2.envs.geometry`).
    """

    inst: _Instance
    placed: np.ndarray  # (n,) bool
    pos: np.ndarray  # (n, 3) int64
    size: np.ndarray  # (n, 3) int64
    order: np.ndarray  # (n,) placement step of each item, -1 if unplaced
    t: int
    extents: np.ndarray  # (3,) int64
    placed_volume: float
    cand_row: np.ndarray  # (M,) orientation row per candidate, M <= K
    cand_pos: np.ndarray  # (M, 3)
    cand_ext: np.ndarray  # (M, 3) extents after the move
    n_raw_candidates: int  # before pruning to K


class StateChecks:
    """``set_state``'s checks of :class:`~sb3_r2.envs.binpack.BinPackEnv`: a state must come from an env of the same
    configuration (dimension, item count, support, ``max_candidates``) and hold consistent arrays."""

    dim: int
    n_items: int
    support: bool
    max_candidates: int
    _checked: dict[int, _Instance]  # the instances already checked, by id (at most 64)

    def _check_state(self, state: Any) -> None:
        """Everything the kernels and ``step`` rely on, in O(1) per state (the search sets states all the
        time); the instance's tables are checked once per instance."""
        if not isinstance(state, BinPackState):
            raise TypeError(f"expected a BinPackState, got {type(state).__name__}")
        inst = state.inst
        if self._checked.get(id(inst)) is not inst:
            self._check_instance(inst)
            if len(self._checked) >= 64:
                self._checked.pop(next(iter(self._checked)))
            self._checked[id(inst)] = inst
        n = len(inst.items)
        t = state.t
        if not _is_int(t) or not 0 <= t <= n:
            raise ValueError(f"state: step t={t!r} is not an integer in [0, {n}]")
        # the common case in one expression (a few microseconds); the loop below says what is wrong
        placed, pos, size, order, ext = state.placed, state.pos, state.size, state.order, state.extents
        rows, cpos, cext = state.cand_row, state.cand_pos, state.cand_ext
        nd = np.ndarray
        if type(placed) is type(pos) is type(size) is type(order) is type(ext) is type(rows) is type(cpos) is type(cext) is nd:
            m = rows.shape[0] if rows.ndim == 1 else -1
            if (
                placed.dtype == _BOOL
                and pos.dtype == size.dtype == order.dtype == ext.dtype == rows.dtype == cpos.dtype == cext.dtype == _INT
                and placed.shape == order.shape == (n,)
                and pos.shape == size.shape == (n, 3)
                and ext.shape == (3,)
                and cpos.shape == cext.shape == (m, 3)
                and m <= self.max_candidates
                and (m == 0) == (t == n)
                and np.count_nonzero(placed) == t
            ):
                return
        m = _shape(state.cand_row, np.int64, None)
        if m is None:
            raise ValueError("state: cand_row must be a 1-D int64 array")
        for name, want, dtype in (
            ("placed", (n,), np.bool_),
            ("pos", (n, 3), np.int64),
            ("size", (n, 3), np.int64),
            ("order", (n,), np.int64),
            ("extents", (3,), np.int64),
            ("cand_pos", (m, 3), np.int64),
            ("cand_ext", (m, 3), np.int64),
        ):
            if _shape(getattr(state, name), dtype, len(want)) != want:
                raise ValueError(f"state: {name} must be a {np.dtype(dtype)} array of shape {want}")
        if m > self.max_candidates:
            raise ValueError(f"state: {m} candidates, more than this env's max_candidates={self.max_candidates}")
        if (m == 0) != (t == n):
            raise ValueError(f"state: {m} candidates at step {t} of {n}")
        if np.count_nonzero(state.placed) != t:
            raise ValueError(f"state: {np.count_nonzero(state.placed)} items placed at step {t}")

    def _check_instance(self, inst: Any) -> None:
        if not isinstance(inst, _Instance):
            raise TypeError(f"state: expected the env's instance record, got {type(inst).__name__}")
        items = inst.items
        if not isinstance(items, np.ndarray) or items.ndim != 2 or items.shape[1] != self.dim:
            got = f"{items.shape[1]}D items" if isinstance(items, np.ndarray) and items.ndim == 2 else "malformed items"
            raise ValueError(f"state: this env is {self.dim}D, the state has {got}")
        n = len(items)
        if not 1 <= n <= self.n_items:
            raise ValueError(f"state: {n} items, this env holds 1 to {self.n_items}")
        if inst.support is not self.support:
            raise ValueError(f"state: made with support={inst.support}, this env has support={self.support}")
        if inst.max_candidates != self.max_candidates:
            raise ValueError(f"state: made with max_candidates={inst.max_candidates}, this env has {self.max_candidates}")
        r = _shape(inst.o_item, np.int64, None)
        for name, want, dtype in (
            ("dims_sorted", (n, self.dim), np.float64),
            ("o_size", (r, 3), np.int64),
            ("cls", (n,), np.int64),
            ("volumes", (n,), np.float64),
        ):
            if _shape(getattr(inst, name), dtype, len(want)) != want:
                raise ValueError(f"state: instance {name} must be a {np.dtype(dtype)} array of shape {want}")
        if r and (inst.o_item.min() < 0 or inst.o_item.max() >= n or inst.o_size.min() <= 0):
            raise ValueError("state: instance orientation table out of range")
        if n and (inst.cls.min() < 0 or inst.cls.max() >= n):
            raise ValueError("state: instance shape classes out of range")
        _check_instance_numbers(inst, self.dim)


def _check_instance_numbers(inst: _Instance, dim: int) -> None:
    """The instance's sides in ``[1, MAX_ITEM_SIDE]`` and its volumes and ideal cost those of its items (the reward
    ``C*/C`` divides by them): once per instance, so a tampered record cannot give a wrong reward or divide by 0."""
    from sb3_r2.envs.geometry import MAX_ITEM_SIDE, ideal_cost, item_volumes, total_volume

    items = inst.items
    if items.dtype != _INT or (items.size and (items.min() < 1 or items.max() > MAX_ITEM_SIDE)):
        raise ValueError(f"state: instance items must be int64 sides in [1, {MAX_ITEM_SIDE}]")
    if inst.o_size.size and inst.o_size.max() > MAX_ITEM_SIDE:
        raise ValueError("state: instance orientation table out of range")
    total = total_volume(items)
    if not np.array_equal(inst.volumes, item_volumes(items)) or inst.total_volume != float(total):
        raise ValueError("state: instance volumes are not those of its items")
    if inst.ideal_cost != ideal_cost(total, dim) or not inst.ideal_cost > 0:
        raise ValueError(f"state: instance ideal cost {inst.ideal_cost!r} is not that of its items")
    if not (isinstance(inst.scale, float) and math.isfinite(inst.scale) and inst.scale > 0):
        raise ValueError(f"state: instance scale {inst.scale!r} is not a positive finite number")


def check_packing_range(pos: np.ndarray, size: np.ndarray, items: np.ndarray, extents: np.ndarray | None = None) -> None:
    """Refuse positions (and ``extents``) a packing of ``items`` cannot have before its reward is computed from them:
    negative, or beyond all items side by side (O(n), once per finished game, so ``set_state``'s check stays O(1)).

    :raises ValueError: one line.
    """
    reach = int(items.max(axis=1).sum()) if len(items) else 0
    bad = pos.size and (pos.min() < 0 or size.min() < 0 or int((pos + size).max()) > reach)
    if bad or (extents is not None and (extents.min() < 0 or int(extents.max()) > reach)):
        raise ValueError(f"state: positions outside [0, {reach}], beyond any packing of its items")


_BOOL = np.dtype(np.bool_)
_INT = np.dtype(np.int64)


def _shape(a: Any, dtype: type, ndim: int | None) -> Any:
    """``a.shape`` (``a.shape[0]`` when ``ndim`` is None, for a 1-D array) if ``a`` is an ndarray of
    ``dtype`` with ``ndim`` (or 1) dimensions, else ``None``."""
    if not isinstance(a, np.ndarray) or a.dtype != dtype or a.ndim != (ndim or 1):
        return None
    return a.shape[0] if ndim is None else a.shape

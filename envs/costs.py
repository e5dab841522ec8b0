"""Costs and rewards of packings (R2 paper, sec. 3.2): the minimal bin's cost ``C``, the ideal square/cube's
``C*``, the reward ``C*/C`` and the volume utilisation, in exact integer arithmetic where it matters.

Array shapes: ``N`` items, ``dim`` 2 or 3, in the env's own coordinates (not the internal 3D embedding of
:mod:`sb3_r2.envs.geometry`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "bin_cost",
    "ideal_cost",
    "item_volumes",
    "packing_cost",
    "packing_reward",
    "packing_utilisation",
    "total_volume",
]


def item_volumes(items: np.ndarray) -> np.ndarray:
    """Area/volume of every item in float64 (exact for sides up to
    :data:`~sb3_r2.envs.instances.MAX_ITEM_SIDE`; the int64 product overflows silently from sides of about
    ``2.1e6`` in 3D).

    :param items: item dimensions, shape ``(N, dim)``.
    :return: shape ``(N,)`` float64.
    """
    return np.prod(np.asarray(items, dtype=np.float64), axis=1)


def total_volume(items: np.ndarray) -> int:
    """Total area/volume of the items as an exact Python int (no int64 overflow, no float rounding)."""
    return sum(math.prod(int(v) for v in it) for it in np.asarray(items).tolist())


def bin_cost(extents: np.ndarray) -> np.ndarray:
    """Cost ``C`` of the minimal bin (sec. 3.2): ``W + H`` in 2D, ``LW + WH + LH`` in 3D.

    :param extents: bin extents, shape ``(..., dim)``.
    :return: costs, shape ``(...)``.
    """
    e = np.asarray(extents, dtype=np.float64)
    if e.shape[-1] == 2:
        return e[..., 0] + e[..., 1]
    return e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 0] * e[..., 2]


def packing_cost(positions: np.ndarray, sizes: np.ndarray) -> float:
    """Cost ``C`` (:func:`bin_cost`) of the minimal bin around a packing, in float64.

    :param positions: corners, shape ``(N, dim)``.
    :param sizes: rotated sizes, shape ``(N, dim)``.
    """
    far = np.asarray(positions, dtype=np.int64) + np.asarray(sizes, dtype=np.int64)
    return float(bin_cost(far.max(axis=0)))


def ideal_cost(total_volume: float, dim: int) -> float:
    """Cost ``C*`` of the ideal square/cube whose area/volume equals ``total_volume``.

    :param total_volume: a non-negative area/volume; pass an exact int (:func:`total_volume`) for large
        instances, so that perfect squares/cubes are recognised exactly.
    :raises ValueError: a negative or non-finite volume (which an overflowed product would be).
    """
    if not total_volume >= 0 or not (isinstance(total_volume, int) or math.isfinite(total_volume)):
        raise ValueError(f"total volume must be finite and non-negative, got {total_volume!r}")
    side = float(total_volume) ** (1.0 / dim)
    # exact for perfect squares/cubes, so an optimal packing scores exactly 1.0
    root = round(side)
    if isinstance(total_volume, (int, np.integer)):
        v = int(total_volume)  # the float root may be off by one beyond 2**53
        while root > 0 and root**dim > v:
            root -= 1
        while (root + 1) ** dim <= v:
            root += 1
    if root**dim == total_volume:
        side = float(root)
    return 2.0 * side if dim == 2 else 3.0 * side * side


def packing_reward(items: np.ndarray, positions: np.ndarray, sizes: np.ndarray) -> float:
    """MDP terminal reward ``C*/C`` (eq. 1) recomputed from a complete packing.

    :param items: item dimensions, shape ``(N, dim)``.
    :param positions: bottom-left(-front) corners, shape ``(N, dim)``.
    :param sizes: rotated sizes, shape ``(N, dim)``.
    """
    items = np.asarray(items, dtype=np.int64)
    dim = items.shape[1]
    extents = (np.asarray(positions, dtype=np.int64) + np.asarray(sizes, dtype=np.int64)).max(axis=0)
    return float(ideal_cost(total_volume(items), dim) / bin_cost(extents))


def packing_utilisation(positions: np.ndarray, sizes: np.ndarray) -> float:
    """Volume utilisation of a complete packing: the items' total area/volume over that of the minimal bin around
    them (the box from the origin to the far corner of the placements); 1.0 exactly on a packing without gaps.

    Reported beside ``C*/C`` because the packing literature compares it (Attend2Pack's random-box table, Zhang et
    al. 2021) and because it stays meaningful where ``C*`` (an ideal square/cube) cannot be reached. Exact integer
    arithmetic up to the final division.

    :param positions: corners, shape ``(N, dim)``.
    :param sizes: rotated sizes, shape ``(N, dim)``.
    """
    pos, siz = np.asarray(positions, dtype=np.int64), np.asarray(sizes, dtype=np.int64)
    if len(siz) == 0:
        raise ValueError("a packing of no items has no utilisation")
    extents = (pos + siz).max(axis=0).tolist()
    return total_volume(siz) / math.prod(int(e) for e in extents)

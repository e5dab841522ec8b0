"""What :class:`~sb3_r2.envs.binpack.BinPackEnv` derives from its arguments before it builds its spaces: the
instance set it cycles through, and the defaults of its candidate cap ``K`` and of its side."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from sb3_r2.envs.geometry import check_item_sides
from sb3_r2.envs.instances import InstanceSet, load_instances, parse_items

__all__ = ["MAX_CANDIDATES", "as_instance_set", "default_max_candidates", "default_side"]

#: Largest action space ``K``: every observation holds a ``(K, 3 dim + 4)`` float32 array, 52 MB at this size.
MAX_CANDIDATES = 1_000_000


def default_max_candidates(dim: int, n_items: int) -> int:
    """Default candidate cap ``K``: ``32 + 8 N`` in 2D, ``32 + 24 N`` in 3D.

    Chosen from measured candidate counts (``benchmarks/bench_env.py``) so that pruning is rare at 10
    to 30 items while observation tensors stay small.
    """
    return 32 + (8 if dim == 2 else 24) * n_items


def default_side(dim: int, n_items: int) -> int:
    """The paper's side 10, or the least side whose square/cube can be cut into ``n_items`` integer items
    when 10 is too small (150 items in 2D: 13)."""
    side = max(10, int(round(n_items ** (1.0 / dim))) - 1)
    while side**dim < n_items:
        side += 1
    return side


def as_instance_set(instances: InstanceSet | str | os.PathLike | Any, dim: int) -> InstanceSet:
    """``instances`` (an :class:`InstanceSet`, a path of an instances file, or a list of ``(N_i, dim)`` item
    arrays) as a checked, non-empty :class:`InstanceSet` of dimension ``dim``.

    :raises TypeError: another kind of value.
    :raises ValueError: an empty set, another dimension, or an item side out of range.
    """
    if isinstance(instances, (str, os.PathLike)):
        instances = load_instances(instances)
    elif not isinstance(instances, InstanceSet):
        try:
            instances = list(instances)
        except TypeError:
            raise TypeError(
                f"instances must be an InstanceSet, a path or a list of item arrays, got {type(instances).__name__}"
            ) from None
        instances = InstanceSet(
            dim, [parse_items(np.asarray(x).tolist(), dim, where=f"instances[{k}]") for k, x in enumerate(instances)]
        )
    if len(instances) == 0:
        raise ValueError("instances is empty: give at least one instance")
    if instances.dim != dim:
        raise ValueError(f"instances are {instances.dim}D but the environment is {dim}D")
    for k, items in enumerate(instances.items):
        check_item_sides(items, f"instance {instances.ids[k]!r}")
    return instances

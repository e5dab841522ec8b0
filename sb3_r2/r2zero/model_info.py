"""What a model was trained on: ``R2Zero.trained_on``, a small JSON dict saved with the model.

``{"problem": "binpack", "dim": 3, "n_items": 10, "side": 10}`` for the bin-packing envs of the R2 paper
(Laterre et al. 2018, appendix A: items cut from a square/cube of integer ``side``). It is read from the env at
construction (:func:`trained_on_from_env`); a file saved before it existed gets what its observation space tells
(:func:`trained_on_from_space`: the dimension from the candidate features ``3 * dim + 4``, the item count from the
rows of ``item_features``; the side is unknown, ``None``). A model trained on instances of another family than the
paper's cut ones (:mod:`sb3_r2.envs.generator`) also has ``"generator"`` (``"uniform"`` or ``"mixed"``) and its
``"edge_min"`` and ``"edge_max"``; without ``"generator"`` it was trained on cut instances (:func:`generator_of`), as
every model saved before the key existed. Nothing here imports torch, so the shipped models'
catalogue (:mod:`sb3_r2.r2zero.shipped`) reads it from the zip alone.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_r2.problems.binpack import is_binpack_env

__all__ = [
    "check_trained_on",
    "describe",
    "generator_of",
    "instance_side",
    "trained_on_from_env",
    "trained_on_from_space",
]

#: the keys every ``trained_on`` has (``None`` where unknown)
KEYS = ("problem", "dim", "n_items", "side")
#: the families ``"generator"`` may name
_FAMILIES = ("cut", "uniform", "mixed")


def generator_of(trained_on: dict[str, Any]) -> str:
    """The family a model was trained on: its ``"generator"``, ``"cut"`` when absent (the paper's instances)."""
    return trained_on.get("generator") or "cut"


def _int_or_none(value: Any) -> int | None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        return None
    return int(value)


def instance_side(items: np.ndarray) -> int:
    """The side of the square/cube an instance was cut from (appendix A), read from its total area/volume:
    ``round(sum(prod(items, axis=1)) ** (1 / dim))``, exact for the generator's instances.

    :param items: ``(N, dim)`` item sides.
    """
    items = np.asarray(items, dtype=np.float64)
    total = float(np.prod(items, axis=1).sum())
    return max(1, int(round(total ** (1.0 / items.shape[1]))))


def trained_on_from_space(observation_space: Any) -> dict[str, Any]:
    """What a candidate-set observation space tells: ``dim`` from the candidate features (``3 * dim + 4``),
    ``n_items`` from the rows of ``item_features``; ``side`` is ``None``, and so is anything the space lacks.

    :param observation_space: a gymnasium ``Dict`` space, or its plain JSON description
        (:func:`sb3_r2.common.serialization.space_to_spec`), or ``None``.
    """
    out: dict[str, Any] = dict.fromkeys(KEYS)

    def shape(key: str) -> list[int] | None:
        if isinstance(observation_space, spaces.Dict) and key in observation_space.spaces:
            return list(observation_space[key].shape or ())
        if isinstance(observation_space, dict):  # a spec
            sub = observation_space.get("spaces", {}).get(key)
            if isinstance(sub, dict) and isinstance(sub.get("shape"), list):
                return sub["shape"]
        return None

    actions, items = shape("actions"), shape("item_features")
    if actions is not None and len(actions) == 2 and isinstance(actions[1], int) and (actions[1] - 4) // 3 in (2, 3):
        dim = (actions[1] - 4) // 3
        if actions[1] == 3 * dim + 4 and items is not None and len(items) == 2 and items[1] == 3 * dim + 2:
            out.update(problem="binpack", dim=dim, n_items=int(items[0]))
    return out


def trained_on_from_env(env: Any) -> dict[str, Any]:
    """What ``env`` generates: ``problem`` (the env's ``problem`` attribute, ``"binpack"`` for a
    :class:`~sb3_r2.envs.binpack.BinPackEnv`), ``dim``, ``n_items`` and ``side``, each ``None`` when the env does
    not say. An env cycling through given instances gets the side of its instances when they all share one.

    :param env: a gymnasium env (unwrapped here), a single-env ``VecEnv``, or ``None``.
    """
    if env is None:
        return dict.fromkeys(KEYS)
    if hasattr(env, "envs") and len(getattr(env, "envs", ())) >= 1:  # a DummyVecEnv
        env = env.envs[0]
    base = getattr(env, "unwrapped", env)
    binpack = is_binpack_env(base)
    problem = getattr(base, "problem", None)
    if problem is None and binpack:
        problem = "binpack"
    out = {
        "problem": problem if isinstance(problem, str) else None,
        "dim": _int_or_none(getattr(base, "dim", None)),
        "n_items": _int_or_none(getattr(base, "n_items", None)),
        "side": _int_or_none(getattr(base, "side", None)),
    }
    instances = getattr(base, "_instances", None)
    family = {"name": getattr(base, "generator", "cut"), "edge_min": getattr(base, "edge_min", None)}
    family["edge_max"] = getattr(base, "edge_max", None)
    if binpack and instances is not None:
        sides = {instance_side(items) for items in instances.items}
        out["side"] = sides.pop() if len(sides) == 1 else None
        family = instances.generator or {"name": "cut"}
    if binpack and family.get("name", "cut") != "cut":
        out.update(generator=family["name"], edge_min=family.get("edge_min"), edge_max=family.get("edge_max"))
        if family["name"] == "uniform":
            out["side"] = None  # nothing was cut from a square/cube
    return out


def check_trained_on(value: Any, src: str) -> dict[str, Any]:
    """A loaded ``trained_on``: a dict of JSON scalars with the :data:`KEYS` (missing ones ``None``).

    :raises ValueError: anything else (a corrupt or crafted file), in one line naming ``src``.
    """
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise ValueError(f"{src}: bad trained_on {str(value)[:80]!r} (a dict is expected)")
    for k in ("dim", "n_items", "side", "edge_min", "edge_max"):
        v = value.get(k)
        if v is not None and (_int_or_none(v) is None or v < 1):
            raise ValueError(f"{src}: bad trained_on[{k!r}] = {v!r} (a positive integer or null is expected)")
    if value.get("problem") is not None and not isinstance(value["problem"], str):
        raise ValueError(f"{src}: bad trained_on['problem'] = {value['problem']!r}")
    if value.get("generator") is not None and value["generator"] not in _FAMILIES:
        raise ValueError(f"{src}: bad trained_on['generator'] = {str(value['generator'])[:40]!r}")
    return {**dict.fromkeys(KEYS), **value}


def describe(trained_on: dict[str, Any]) -> str:
    """``"3D, 10 items, side 10"`` (``"side ?"`` where unknown); ``"3D, 20 items, uniform edges 2 to 15"``;
    ``"3D, 20 items, mixed: side 30 and uniform edges 2 to 15"``."""

    def known(v: Any) -> str:
        return "?" if v is None else str(v)

    about = f"{known(trained_on.get('dim'))}D, {known(trained_on.get('n_items'))} items"
    side, family = f"side {known(trained_on.get('side'))}", generator_of(trained_on)
    edges = f"edges {known(trained_on.get('edge_min'))} to {known(trained_on.get('edge_max'))}"
    if family == "cut":
        return f"{about}, {side}"
    return f"{about}, uniform {edges}" if family == "uniform" else f"{about}, mixed: {side} and uniform {edges}"

"""The env of ``sb3-r2 train``: its id from ``--env`` or from a checkpoint's ``progress.json``, and building it.

An id with a module prefix (``module:Env-v0``) makes gymnasium import that module, i.e. run its code. That is the
user's choice on the command line, but a checkpoint's record is a file anyone could have written: from there only
an id already registered (by the code imported so far) and without a prefix (or with this package's, ``sb3_r2:``,
imported already) is taken, unless the same id is given with ``--env``. Every problem with the id or the record
is one line naming it.
"""

from __future__ import annotations

import importlib
import math
import os
from typing import Any

__all__ = ["DEFAULT_ENV", "make_train_env", "settings_from_record", "spent_from_record"]

#: ``--env`` when none is given
DEFAULT_ENV = "BinPack2D-v0"


def _registered(env_id: str) -> bool:
    import gymnasium as gym

    import sb3_r2  # noqa: F401  (registers the package's envs)

    module, _, name = env_id.rpartition(":")
    # sb3_r2 is imported already: its prefix runs no new code
    return module in ("", "sb3_r2") and name in gym.registry


def settings_from_record(record: dict[str, Any], given_env: str | None, path: str | os.PathLike) -> tuple[str, Any, Any]:
    """``(env, n_items, side)`` of a checkpoint's record, each checked before it is used.

    :param record: the record (:meth:`~sb3_r2.common.checkpoint.TrainingCheckpoint.read`).
    :param given_env: ``--env`` as given on the command line, ``None`` when it was not.
    :param path: the record's file, named in errors.
    :return: the record's values; a missing ``n_items``/``side`` is ``None`` (the command line's then).
    :raises ValueError: an env id that is not registered or has a module prefix (unless ``given_env`` is that
        id), or ``n_items``/``side`` that are not positive integers; one line naming ``path``.
    """
    env = record.get("env", given_env or DEFAULT_ENV)
    if not isinstance(env, str) or not env:
        raise ValueError(f"{path}: its env {str(env)[:60]!r} is not an environment id")
    if env != given_env and not _registered(env):
        why = "has a module prefix, which gymnasium would import" if ":" in env else "is not a registered environment"
        raise ValueError(f"{path}: its env {env[:100]!r} {why}; pass --env {env[:100]} to use it anyway")
    out: list[Any] = [env]
    for key in ("n_items", "side"):
        v = record.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ValueError(f"{path}: its {key} {str(v)[:40]!r} is not a positive integer")
        out.append(v)
    return out[0], out[1], out[2]


def spent_from_record(record: dict[str, Any], clocks: Any, path: str | os.PathLike | None) -> dict[str, float]:
    """The seconds a resumed run had spent, per clock (``{clock}_s`` of the record; 0 when absent).

    :raises ValueError: a value that is not a finite non-negative number; one line naming ``path``.
    """
    spent = {}
    for clock in clocks:
        v = record.get(f"{clock}_s", 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{path}: its {clock}_s {str(v)[:40]!r} is not a finite number of seconds >= 0")
        spent[clock] = float(v)
    return spent


def make_train_env(env: str, n_items: int, side: int, tsp_reward: str, family: dict[str, Any] | None = None) -> Any:
    """``gym.make`` of ``env`` (this package's envs registered first) with the train flags: ``n_items`` are
    cities on ``TSP-v0``, which takes no ``side``.

    :param family: a bin-packing instance family other than ``cut`` (:func:`~sb3_r2.envs.generator.generator_header`),
        given to the env as its ``generator``, ``edge_min`` and ``edge_max``.

    :raises ValueError: an unknown id, a module that does not import, or an env that takes no such settings; one line.
    """
    import gymnasium as gym

    import sb3_r2  # noqa: F401

    module, _, env_id = env.rpartition(":")
    try:
        if module:  # what gym.make would import, the user's choice (sb3_r2 is imported: its envs are registered)
            importlib.import_module(module)
        spec = gym.spec(env_id)
    except (gym.error.Error, ImportError) as e:
        raise ValueError(f"--env {env}: {e}") from None
    kwargs: dict[str, Any] = {"n_items": n_items, "side": side}
    if spec is gym.registry.get("TSP-v0"):
        if family is not None:
            raise ValueError(f"--generator {family['name']} is a bin-packing family; TSP-v0 draws its own cities")
        kwargs = {"n_cities": n_items, "reward": tsp_reward}
    elif family is not None:
        kwargs |= {"generator": family["name"], "edge_min": family.get("edge_min"), "edge_max": family.get("edge_max")}
    try:
        return gym.make(env_id, **kwargs)
    except TypeError as e:  # an env of another kind: it takes no n_items/side
        raise ValueError(f"--env {env}: not an environment R2Zero trains on here ({e})") from None


def calibrate_tsp_threshold(model: Any, env: Any, n_cities: int, mode: str) -> None:
    """With ``mode="greedy"`` on ``TSP-v0``, refill the model's ranking buffer with its own greedy tours' returns
    before it is saved: self-play ranks noisy games, inference plays without noise
    (:mod:`sb3_r2.r2zero.threshold_calibration`). Anything else leaves the model as it is."""
    from sb3_r2.envs.tsp import TSPEnv

    if mode != "greedy" or model.percentile is None or not isinstance(env.unwrapped, TSPEnv):
        return
    from sb3_r2.r2zero.threshold_calibration import calibrate_threshold

    calibrate_threshold(model, n_cities)


def add_tsp_arguments(group: Any) -> None:
    """``train``'s TSP-v0 flags: the terminal reward, and the ranking buffer the model is saved with."""
    group.add_argument(
        "--tsp-reward",
        choices=("length", "nn_ratio"),
        default="nn_ratio",
        help="TSP-v0's terminal reward: minus the length, or minus the length over the nearest-neighbour tour's, "
        "which makes the returns of different instances comparable for the ranking (default: nn_ratio)",
    )
    group.add_argument(
        "--tsp-threshold",
        choices=("greedy", "self-play"),
        default="greedy",
        help="TSP-v0: the ranking buffer the model is saved with: refilled with the returns of the network's own "
        "greedy tours on fresh instances when training ends (sb3_r2.r2zero.threshold_calibration), or the "
        "self-play games' as played (default: greedy)",
    )


def selfplay_rollout_for(env: Any) -> Any:
    """Expert self-play's roll-out for ``env`` (``--selfplay-rollout-mix``): a maker of the ep greedy roll-out
    (:func:`sb3_r2.baselines.rollouts.make_rollout`) for a bin-packing env, ``None`` for any other."""
    import functools

    from sb3_r2.envs.binpack import BinPackEnv

    base = env.unwrapped
    if not isinstance(base, BinPackEnv):
        return None
    from sb3_r2.baselines.rollouts import make_rollout

    return functools.partial(make_rollout, "ep", base.dim, support=base.support)

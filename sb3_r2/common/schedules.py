"""SB3's learning-rate schedules as plain JSON, so that a model trained with one loads without unpickling.

A schedule is a callable of the remaining progress (1 at the start of training, 0 at the end); SB3 pickles it into
a model's ``data``. :func:`schedule_to_spec` describes the schedules users reach for, and :func:`schedule_from_spec`
rebuilds them, with the same formula (so the rates are the same to the last bit):

* SB3's classes ``ConstantSchedule(val)``, ``LinearSchedule(start, end, end_fraction)`` and ``FloatSchedule(inner)``
  (``stable_baselines3.common.utils``; ``BaseAlgorithm`` wraps every rate in a ``FloatSchedule``);
* the closures of SB3's deprecated ``constant_fn``, ``get_linear_fn`` and ``get_schedule_fn`` (described as the
  class each was replaced by: ``ConstantSchedule``, ``LinearSchedule``, ``FloatSchedule``, which compute the same);
* rl-baselines3-zoo's ``SimpleLinearSchedule`` (a ``lin_1e-3`` learning rate in a zoo hyperparameter file:
  ``progress_remaining * initial_value``), rebuilt as rl_zoo3's class when it is installed, else as
  :class:`SimpleLinearSchedule` here, which computes the same.

Only those exact classes and functions are described (a subclass may compute something else); any other callable
gets ``None`` and stays pickled (loading it then needs ``trust_pickle``).
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from stable_baselines3.common import utils as sb3_utils
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

__all__ = ["SimpleLinearSchedule", "schedule_from_spec", "schedule_to_spec"]

#: a ``FloatSchedule`` of a ``FloatSchedule`` ... deeper than this is not a schedule anyone writes
_MAX_DEPTH = 4


class SimpleLinearSchedule:
    """rl-baselines3-zoo's ``SimpleLinearSchedule`` (``rl_zoo3.utils``): ``progress_remaining * initial_value``.

    Used to rebuild a zoo ``lin_<value>`` learning rate where rl_zoo3 is not installed.

    :param initial_value: the rate at the start of training (it falls linearly to 0).
    """

    def __init__(self, initial_value: float | str) -> None:
        self.initial_value = float(initial_value)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial_value

    def __repr__(self) -> str:
        return f"SimpleLinearSchedule(initial_value={self.initial_value})"


def _zoo_class() -> type:
    try:
        from rl_zoo3.utils import SimpleLinearSchedule as ZooSchedule
    except ImportError:
        return SimpleLinearSchedule
    return ZooSchedule


def _is_zoo_schedule(value: Any) -> bool:
    # by name, without importing rl_zoo3 (an optional, slow import) to check
    cls = type(value)
    return cls is SimpleLinearSchedule or (cls.__module__ == "rl_zoo3.utils" and cls.__qualname__ == "SimpleLinearSchedule")


def _inner_code(factory: Callable[..., Any], name: str) -> types.CodeType | None:
    """The code of the closure ``name`` that ``factory`` returns (to recognise SB3's deprecated schedule functions)."""
    code = getattr(factory, "__code__", None)
    consts = code.co_consts if code is not None else ()
    return next((c for c in consts if isinstance(c, types.CodeType) and c.co_name == name), None)


def _closure_vars(fn: Any, factory_name: str, inner: str) -> dict[str, Any] | None:
    """The free variables of ``fn`` when it is the closure ``inner`` of SB3's ``factory_name``, else ``None``."""
    factory = getattr(sb3_utils, factory_name, None)
    code = getattr(fn, "__code__", None)
    if factory is None or code is None or code is not _inner_code(factory, inner) or fn.__closure__ is None:
        return None
    try:
        return {name: cell.cell_contents for name, cell in zip(code.co_freevars, fn.__closure__)}
    except ValueError:  # an empty cell
        return None


def _number(value: Any) -> float | None:
    """``value`` as a finite float (Python or numpy real numbers, not booleans), else ``None``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    out = float(value)
    return out if math.isfinite(out) else None


def _numbers(**values: Any) -> dict[str, float] | None:
    out = {k: _number(v) for k, v in values.items()}
    return None if any(v is None for v in out.values()) else out  # type: ignore[return-value]


def schedule_to_spec(value: Any, depth: int = 0) -> dict[str, Any] | None:
    """A JSON description of the schedule ``value`` (see the module docstring), or ``None`` for any other value.

    :param value: a schedule (a number is not a schedule here: it is JSON already).
    """
    if depth > _MAX_DEPTH:
        return None
    cls = type(value)
    if cls is ConstantSchedule:
        nums = _numbers(val=value.val)
        return None if nums is None else {"type": "ConstantSchedule", **nums}
    if cls is LinearSchedule:
        nums = _numbers(start=value.start, end=value.end, end_fraction=value.end_fraction)
        return None if nums is None else {"type": "LinearSchedule", **nums}
    if cls is FloatSchedule:
        inner = schedule_to_spec(value.value_schedule, depth + 1)
        return None if inner is None else {"type": "FloatSchedule", "schedule": inner}
    if _is_zoo_schedule(value):
        nums = _numbers(initial_value=value.initial_value)
        return None if nums is None else {"type": "SimpleLinearSchedule", **nums}
    if not isinstance(value, types.FunctionType):
        return None
    if (free := _closure_vars(value, "get_linear_fn", "func")) is not None:
        nums = _numbers(start=free.get("start"), end=free.get("end"), end_fraction=free.get("end_fraction"))
        return None if nums is None else {"type": "LinearSchedule", **nums}
    if (free := _closure_vars(value, "constant_fn", "func")) is not None:
        nums = _numbers(val=free.get("val"))
        return None if nums is None else {"type": "ConstantSchedule", **nums}
    if (free := _closure_vars(value, "get_schedule_fn", "<lambda>")) is not None:
        inner = schedule_to_spec(free.get("value_schedule"), depth + 1)
        return None if inner is None else {"type": "FloatSchedule", "schedule": inner}
    return None


def _field(spec: Mapping[str, Any], key: str) -> float:
    if key not in spec:
        raise ValueError(f"{spec.get('type')} schedule without {key!r}")
    out = _number(spec[key])
    if out is None:
        raise ValueError(f"{spec.get('type')} schedule with a bad {key} {str(spec[key])[:40]!r}")
    return out


def schedule_from_spec(spec: Any, depth: int = 0) -> Callable[[float], float]:
    """The schedule described by :func:`schedule_to_spec`.

    :raises ValueError: a malformed description (unknown type, a missing or non-finite number, ``end_fraction <= 0``,
        extra keys, too deep).
    """
    if depth > _MAX_DEPTH or not isinstance(spec, Mapping):
        raise ValueError(f"not a schedule description: {str(spec)[:80]!r}")
    kind = spec.get("type")
    fields = {
        "ConstantSchedule": ("val",),
        "LinearSchedule": ("start", "end", "end_fraction"),
        "SimpleLinearSchedule": ("initial_value",),
        "FloatSchedule": ("schedule",),
    }.get(kind)  # type: ignore[arg-type]
    if fields is None:
        raise ValueError(f"unknown schedule type {str(kind)[:40]!r}")
    extra = sorted(set(spec) - {"type", *fields})
    if extra:
        raise ValueError(f"{kind} schedule with unknown keys {extra}")
    if kind == "FloatSchedule":
        if "schedule" not in spec:
            raise ValueError("FloatSchedule schedule without 'schedule'")
        return FloatSchedule(schedule_from_spec(spec["schedule"], depth + 1))
    nums = {k: _field(spec, k) for k in fields}
    if kind == "ConstantSchedule":
        return ConstantSchedule(nums["val"])
    if kind == "SimpleLinearSchedule":
        return _zoo_class()(nums["initial_value"])
    if not nums["end_fraction"] > 0:  # the schedule divides by it
        raise ValueError(f"LinearSchedule schedule with end_fraction {nums['end_fraction']} (must be > 0)")
    return LinearSchedule(nums["start"], nums["end"], nums["end_fraction"])

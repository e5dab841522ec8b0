"""The argument checks shared by the library: one integer check, one positive-number check, one percentile check.

Each raises a :class:`ValueError` whose one line names the argument and the value it got, so a caller (a
constructor, a loaded file's settings, the command line) reports it as is.
"""

from __future__ import annotations

from numbers import Integral, Real
from typing import Any

__all__ = ["int_at_least", "percentile_or_none", "positive_number"]


def int_at_least(value: Any, low: int, name: str) -> int:
    """``value`` as an ``int``, refused unless it is an integer (not a bool) ``>= low``.

    :raises ValueError: ``"{name} must be an integer >= {low}, got ..."``.
    """
    if isinstance(value, bool) or not isinstance(value, Integral) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def positive_number(value: Any, name: str) -> float:
    """``value`` as a ``float``, refused unless it converts to a number ``> 0`` (``nan`` is refused).

    :raises ValueError: ``"{name} must be a positive number, got ..."``.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not v > 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return v


def percentile_or_none(value: Any, name: str = "percentile") -> float | None:
    """The ranking percentile ``alpha`` of eq. 2 (R2 paper): a real number with ``0 < alpha < 100``, or ``None``
    for Rank-Free (the raw MDP return as the value target).

    :raises ValueError: ``"{name} must be a number in (0, 100) or None (Rank-Free), got ..."``.
    """
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, Real) or not 0.0 < float(value) < 100.0:
        raise ValueError(f"{name} must be a number in (0, 100) or None (Rank-Free), got {value!r}")
    return float(value)

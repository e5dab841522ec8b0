"""Progress of one long solve on stderr: a tqdm bar on a terminal, and elsewhere (a log file, a pipe, a batch job's
output) one line every :data:`PROGRESS_EVERY_S` seconds, where a bar's carriage returns would pile up on one line or
show nothing until the end.

:func:`item_progress` picks one; both take tqdm's ``update``, ``reset``, ``set_description`` and ``close``, so a method
drives either the same way (:mod:`sb3_r2.baselines.extreme_points`, :mod:`sb3_r2.baselines.lego`).
"""

from __future__ import annotations

import sys
import time
from typing import Any

__all__ = ["PROGRESS_EVERY_S", "LineProgress", "item_progress", "show_progress"]

#: seconds between two lines of :class:`LineProgress`
PROGRESS_EVERY_S = 30.0


class LineProgress:
    """tqdm's counting interface, printing ``"DESC: N/TOTAL UNITs, S s"`` on stderr when at least
    :data:`PROGRESS_EVERY_S` seconds (wall clock) have passed since the start or the last line, checked at each
    update; and, if it printed any, one last line at :meth:`close`. A solve shorter than that prints nothing."""

    def __init__(self, total: int, desc: str, unit: str) -> None:
        self.total, self.desc, self.unit, self.n = int(total), desc, unit, 0
        self._t0 = self._last = time.monotonic()
        self._printed = False

    def _line(self) -> None:
        print(f"{self.desc}: {self.n}/{self.total} {self.unit}s, {time.monotonic() - self._t0:.0f} s", file=sys.stderr)
        sys.stderr.flush()
        self._printed = True
        self._last = time.monotonic()

    def update(self, k: int = 1) -> None:
        self.n += int(k)
        if time.monotonic() - self._last >= PROGRESS_EVERY_S:
            self._line()

    def reset(self, total: int | None = None) -> None:
        self.n = 0
        if total is not None:
            self.total = int(total)

    def set_description(self, desc: str) -> None:
        self.desc = desc

    def close(self) -> None:
        if self._printed:
            self._line()


def show_progress(show: bool | None, total: int, min_total: int) -> bool:
    """Whether a solve of ``total`` steps shows progress: as asked (``show`` True/False), else a bar on a terminal from
    ``min_total`` steps, and off a terminal always, since :class:`LineProgress` prints nothing in a solve shorter
    than :data:`PROGRESS_EVERY_S` and a long one of a few hundred items is otherwise silent for minutes."""
    if show is not None:
        return bool(show)
    return total >= min_total or not sys.stderr.isatty()


def item_progress(total: int, desc: str, unit: str, *, show: bool | None) -> Any:
    """A progress display for ``total`` steps of one solve: with ``show`` True a tqdm bar wherever stderr goes (as
    asked); with ``show`` None a tqdm bar on a terminal and a :class:`LineProgress` elsewhere; ``None`` for ``show``
    False."""
    if show is False:
        return None
    if show or sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)
    return LineProgress(total, desc, unit)

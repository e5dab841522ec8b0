"""SB3 callbacks shared by the training entry points."""

from __future__ import annotations

import time
from collections.abc import Callable

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["CLOCKS", "StopTrainingOnTimeBudget"]

#: ``"cpu"``: this process's CPU time (user + system, all threads), which a busy machine barely changes;
#: ``"wall"``: elapsed wall-clock time.
CLOCKS: dict[str, Callable[[], float]] = {"cpu": time.process_time, "wall": time.perf_counter}


class StopTrainingOnTimeBudget(BaseCallback):
    """Stop ``learn`` at the first move after ``seconds`` of training time have been spent.

    The budget counts from ``on_training_start`` and includes what an earlier run already spent
    (``spent``), so a resumed run stops at the same total. Games unfinished at the stop are dropped, as on
    any early stop of :meth:`~sb3_r2.r2zero.R2Zero.learn`.

    :param seconds: the budget, ``> 0``.
    :param clock: ``"cpu"`` (default) or ``"wall"``, see :data:`CLOCKS`.
    :param spent: seconds of the budget already used by an earlier run.
    :param verbose: 1 prints a line when the budget stops training.
    """

    def __init__(self, seconds: float, *, clock: str = "cpu", spent: float = 0.0, verbose: int = 0) -> None:
        super().__init__(verbose)
        if not float(seconds) > 0:
            raise ValueError(f"the time budget must be > 0 seconds, got {seconds!r}")
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {sorted(CLOCKS)}, got {clock!r}")
        self.seconds = float(seconds)
        self.clock = clock
        self.spent_before = float(spent)
        self._t0 = 0.0

    @property
    def spent(self) -> float:
        """Seconds of the budget used so far, this run and earlier ones."""
        return self.spent_before + CLOCKS[self.clock]() - self._t0

    @property
    def exhausted(self) -> bool:
        return self.spent >= self.seconds

    def _on_training_start(self) -> None:
        self._t0 = CLOCKS[self.clock]()

    def _on_step(self) -> bool:
        if self.exhausted:
            if self.verbose:
                print(f"time budget of {self.seconds:.0f} {self.clock} seconds spent: stopping at {self.num_timesteps} moves")
            return False
        return True

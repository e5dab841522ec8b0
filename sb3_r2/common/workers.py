"""Worker processes: how many a run may start (``--jobs``), and their end when the process that started them dies.

More processes than CPUs only share the same cores (each solve then takes longer, and every worker holds its
own copy of torch and the model), so ``--jobs`` is capped at the CPUs this process may run on. A worker started
by a pool outlives a parent killed by ``kill -9`` (nothing tells it); :func:`exit_with_parent` makes the kernel
kill it then (Linux's ``PR_SET_PDEATHSIG``), with a thread that polls the parent's pid as a fallback elsewhere.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time

__all__ = ["PARENT_POLL_S", "check_jobs", "cpu_count", "exit_with_parent"]

#: seconds between two looks at the parent's pid by the fallback thread of :func:`exit_with_parent`
PARENT_POLL_S = 0.5

_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


def cpu_count() -> int:
    """CPUs this process may run on (its affinity mask where the system has one, e.g. under ``taskset``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_jobs(jobs: int, flag: str = "--jobs") -> None:
    """Refuse more worker processes than :func:`cpu_count`.

    :raises ValueError: one line naming ``flag`` and the cap.
    """
    n = cpu_count()
    if jobs > n:
        raise ValueError(f"{flag} {jobs} is more than the {n} CPUs this process may use: give at most {n}")


def _parent_death_signal() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; whether it could."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def exit_with_parent(parent_pid: int) -> None:
    """Make this (worker) process end as soon as ``parent_pid`` is no longer its parent, i.e. the parent died.

    The kernel's death signal acts even while the worker runs compiled code holding the GIL; the polling thread
    (every :data:`PARENT_POLL_S` s) covers systems without it. A parent already gone ends the worker here.
    """
    _parent_death_signal()
    if os.getppid() != parent_pid:  # it died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent_pid:
                with contextlib.suppress(Exception):
                    sys.stderr.flush()
                os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()

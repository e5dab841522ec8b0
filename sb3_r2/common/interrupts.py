"""Signals that stop a command, and what the handlers become once one did.

A command stopped by SIGINT or SIGTERM prints its one line and returns ``128 + signal``. When it runs as the
``sb3-r2`` process (:func:`sb3_r2.experiments.cli.console_main`), that process exits right after, and restoring Python's
default handlers then would let a second Ctrl-C during the interpreter's shutdown (torch and numba take a
moment) kill it with a traceback and status -2. So there the signals stay ignored; called in-process (tests,
a notebook), the previous handlers come back as usual.
"""

from __future__ import annotations

import signal
from typing import Any

__all__ = ["STOP_SIGNALS", "mark_command_process", "restore_handlers"]

#: the signals a command stops on: Ctrl-C, and ``kill``'s default
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_command_process = False


def mark_command_process() -> None:
    """Say that this process is the ``sb3-r2`` command: it exits when the command returns."""
    global _command_process
    _command_process = True


def restore_handlers(previous: dict[int, Any], *, stopped: bool) -> None:
    """Put back the ``previous`` handlers, or, in the command's process after a signal ``stopped`` it, ignore the
    signals until it exits."""
    for sig, handler in previous.items():
        signal.signal(sig, signal.SIG_IGN if stopped and _command_process else handler)

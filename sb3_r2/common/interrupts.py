"""Signals that stop a command, and what the handlers become once one did.

A command stopped by SIGINT or SIGTERM prints its one line and returns ``128 + signal``. When it runs as the
``sb3-r2`` process (:func:`sb3_r2.experiments.cli.console_main`), that process exits right after, and restoring Python's
default handlers then would let a second Ctrl-C during the interpreter's shutdown (torch and numba take a
moment) kill it with a traceback and status -2. So there the signals stay ignored; called in-process (tests,
a notebook), the previous handlers come back as usual.

The same holds once a command has written all its files (``finished``): a SIGTERM then, during its summary line or
the interpreter's shutdown, would kill the process with status 143 and no word, as if the run had failed although its
files are whole. A command whose files are complete exits 0 whatever signal comes after that; one that arrives during
its last, short writes is only noted (``solve`` and ``train`` say so in a line), and those writes complete.
"""

from __future__ import annotations

import os
import signal
from typing import Any

__all__ = ["STOP_SIGNALS", "is_interrupt", "late_signal_line", "mark_command_process", "restore_handlers"]

#: the signals a command stops on: Ctrl-C, and ``kill``'s default
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_command_process = False


def mark_command_process() -> None:
    """Say that this process is the ``sb3-r2`` command: it exits when the command returns."""
    global _command_process
    _command_process = True


def restore_handlers(previous: dict[int, Any], *, stopped: bool, finished: bool = False) -> None:
    """Put back the ``previous`` handlers, or, in the command's process after a signal ``stopped`` it or once its
    files are complete (``finished``), ignore the signals until it exits."""
    for sig, handler in previous.items():
        signal.signal(sig, signal.SIG_IGN if (stopped or finished) and _command_process else handler)


def late_signal_line(command: str, signum: int, written: str | os.PathLike) -> str:
    """The line of a command that a signal reached during its last writes, which completed: ``"sb3-r2 solve: SIGTERM
    came once the work was done; wrote o.json whole"`` (the command then exits 0)."""
    return f"sb3-r2 {command}: {signal.Signals(signum).name} came once the work was done; wrote {os.fspath(written)} whole"


def is_interrupt(e: BaseException) -> bool:
    """Whether ``e`` is a Ctrl-C, or an error raised because of one: a KeyboardInterrupt raised while numba's
    dispatcher runs a compiled function comes out as ``SystemError: CPUDispatcher(...) returned a result with an
    exception set``, the KeyboardInterrupt as its cause."""
    seen: set[int] = set()
    todo: list[BaseException] = [e]
    while todo:
        x = todo.pop()
        if id(x) in seen:
            continue
        seen.add(id(x))
        if isinstance(x, KeyboardInterrupt):
            return True
        todo += [c for c in (x.__cause__, x.__context__) if c is not None]
    return False

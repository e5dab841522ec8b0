"""An exclusive lock on an output file for the length of a run, so that two runs never write one file.

Two ``sb3-r2 solve`` runs on one ``--out`` would share its partial file: the first to finish removes it, and the
other's next append re-creates it without its header (a later run could then resume the wrong packings). The lock
is an ``flock`` (POSIX advisory lock) on ``OUT.lock`` beside the file, taken without waiting: the second run is
refused at once, with the first one's process id and what it does, which the holder writes into the lock file. The
kernel releases the lock when its process ends however it ends (``kill -9`` too), so a lock file left by a killed
run never blocks the next one; a run that ends normally removes it. Standard library only, as
:mod:`sb3_r2.common.files`.
"""

from __future__ import annotations

import contextlib
import os
import stat
import time
from collections.abc import Iterator

__all__ = ["OutputInUseError", "exclusive_lock", "lock_path"]

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock, the run goes unlocked
    fcntl = None  # type: ignore[assignment]


class OutputInUseError(ValueError):
    """Another run holds the lock on the file this one would write."""


def lock_path(path: str | os.PathLike) -> str:
    """The lock file of ``path``: ``x.json`` -> ``x.json.lock``."""
    return os.fspath(path) + ".lock"


def _holder(fd: int) -> str:
    """What the lock file says about the run holding it (written by :func:`exclusive_lock`)."""
    with contextlib.suppress(OSError, UnicodeDecodeError):
        text = os.pread(fd, 1000, 0).decode("utf-8").strip()
        if text:
            return " ".join(text.split())  # one line, whatever the file holds
    return "process unknown"


def _open_locked(lock: str, path: str, flag: str) -> int:
    """Open (or create) ``lock`` and take its lock without waiting; the descriptor, locked."""
    while True:
        try:
            # no symbolic link: a crafted OUT.lock pointing at another file must not be truncated below
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666)
        except OSError as e:
            raise ValueError(f"cannot lock {path}: cannot create {lock} ({e.strerror or e})") from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise ValueError(f"cannot lock {path}: {lock} is not a regular file")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise OutputInUseError(
                    f"{flag} {path} is being written by another run ({_holder(fd)}): wait for it to end, or choose "
                    f"another {flag}"
                ) from None
            # the holder before us may have removed the file between our open and our lock: then we locked a
            # file nobody else will ever see, and must lock the one now at that name
            with contextlib.suppress(FileNotFoundError):
                if os.path.samestat(os.fstat(fd), os.stat(lock, follow_symlinks=False)):
                    return fd
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike, *, owner: str, flag: str = "--out") -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (through :func:`lock_path`) for the block; the lock file is removed after it.

    :param path: the file the run writes.
    :param owner: what the run does, for the message another run gets (``"solving with lego"``).
    :param flag: how the messages name it (``"--out"``).
    :raises OutputInUseError: one line naming the run that holds it (its process id, start and ``owner``).
    :raises ValueError: one line, when the lock file cannot be created or is not a regular file.
    """
    path = os.fspath(path)
    if fcntl is None:  # pragma: no cover
        yield
        return
    lock = lock_path(path)
    fd = _open_locked(lock, path, flag)
    try:
        since = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        with contextlib.suppress(OSError):  # only a description: a full disk must not stop the run here
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()}, since {since}: {owner[:300]}\n".encode(), 0)
        yield
    finally:
        # removed while still held: a run waiting to open it then finds it gone and makes a fresh one
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)

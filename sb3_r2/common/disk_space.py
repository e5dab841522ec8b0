"""A full disk: one line instead of a traceback, free space checked before training, and room kept for the model.

``train`` checks before its first iteration that each file system it writes to has room for one checkpoint set
and the final files (:func:`check_free_space`, with the upper bounds of :func:`model_bytes_bound` and
:func:`replay_bytes_bound`), and a run without checkpoints (``--checkpoint-every 0``), whose whole training would
otherwise be lost at a failed final save, holds that room as a preallocated file (:class:`SpaceReserve`) that it
gives back just before the save. Standard library and numpy only (the bounds read the model they are given).
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import math
import os
import re
import shutil
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "DiskFullError",
    "SpaceReserve",
    "check_free_space",
    "disk_full_message",
    "is_disk_full",
    "model_bytes_bound",
    "replay_bytes_bound",
]

#: the errors of a write that found no room: the device, the user's quota, the largest file allowed
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG})
_MIB = 1 << 20


class DiskFullError(OSError):
    """A write found no room; the message is the whole line to show (what was not written, what was kept)."""

    def __init__(self, line: str, code: int = errno.ENOSPC) -> None:
        super().__init__(code, line)
        self.line = line

    def __str__(self) -> str:
        return self.line


def is_disk_full(e: BaseException) -> bool:
    """Whether ``e`` is a write that found no room (:data:`DISK_FULL_ERRNOS`)."""
    return isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS


def disk_full_message(e: OSError) -> str:
    """One line for a disk-full ``e``: ``"cannot write m.zip (No space left on device)"``."""
    if isinstance(e, DiskFullError):
        return e.line
    what = os.fspath(e.filename) if e.filename is not None else "a file"
    return f"cannot write {what} ({e.strerror or os.strerror(e.errno or errno.ENOSPC)})"


def _existing(path: str | os.PathLike) -> str:
    """``path``, or its nearest folder that exists (the file system it will be written to)."""
    p = os.path.abspath(os.fspath(path))
    while not os.path.exists(p):
        p = os.path.dirname(p)
    return p


def check_free_space(needs: Sequence[tuple[str | os.PathLike, int, str]]) -> None:
    """Check that each file system has room for what will be written to it.

    :param needs: ``(path, bytes, what)``: ``bytes`` to be written at ``path`` (a file or a folder, existing or not),
        ``what`` says what for the message (``"one checkpoint set"``); the needs on one file system add up.
    :raises ValueError: one line naming the folder, its free space and what needs more.
    """
    by_device: dict[int, tuple[str, int, list[str]]] = {}
    for path, size, what in needs:
        where = _existing(path)
        dev = os.stat(where).st_dev
        folder, total, whats = by_device.get(dev, (where if os.path.isdir(where) else os.path.dirname(where), 0, []))
        by_device[dev] = (folder, total + int(size), [*whats, what])
    for folder, total, whats in by_device.values():
        free = shutil.disk_usage(folder).free
        if free < total:
            raise ValueError(
                f"not enough free space in {folder}: {free / _MIB:.1f} MiB free, {' and '.join(whats)} "
                f"{'need' if len(whats) > 1 else 'needs'} up to "
                f"{math.ceil(total / _MIB)} MiB: free some space or write elsewhere"
            )


def model_bytes_bound(model: Any) -> int:
    """An upper bound of the size of ``model.save``'s file at any point of training, from the model's sizes (nothing
    is written): the parameters three times (the network, and Adam's two moments after the first update), the
    observation space's bounds four times (pickled in base64 in the settings, low and high), and 256 KiB for the
    rest (settings, counters, the ranked-reward buffer, zip and torch headers)."""
    params = sum(p.numel() * p.element_size() for p in model.policy.parameters())
    space = model.observation_space
    boxes = space.spaces.values() if hasattr(space, "spaces") else [space]
    bounds = sum(2 * math.prod(b.shape) * np.dtype(b.dtype).itemsize for b in boxes if getattr(b, "shape", None))
    return 3 * params + 4 * bounds + (256 << 10)


def replay_bytes_bound(model: Any) -> int:
    """An upper bound of the size of ``model.save_replay_buffer``'s file with ``D`` full: ``replay_games`` games of
    the env's moves, each with every candidate's features, mask and policy, and the item features."""
    space = model.observation_space
    per_move = 8 + 8  # the move's candidate count, and a share of the game's counts
    for key in ("actions", "action_mask", "item_features"):
        box = space.spaces.get(key) if hasattr(space, "spaces") else None
        if box is not None:
            per_move += math.prod(box.shape) * (1 if key == "action_mask" else 4)  # float32, or bool
    k = math.prod(space.spaces["action_mask"].shape) if hasattr(space, "spaces") and "action_mask" in space.spaces else 0
    per_move += 4 * k  # the policy target
    base = model.env.envs[0].unwrapped if hasattr(model.env, "envs") else model.env.unwrapped
    items = space.spaces.get("item_features") if hasattr(space, "spaces") else None
    moves = int(getattr(base, "n_items", 0) or getattr(base, "n_cities", 0) or (items.shape[0] if items is not None else 1))
    return int(model.replay_games) * moves * per_move + (64 << 10)


def _remove_stale(name: str) -> None:
    """Remove the reserves for ``name`` that a killed run left (``kill -9``: no clean-up ran): those whose process,
    named in the file name (:data:`~sb3_r2.common.files.TEMP_NAME`), has ended."""
    folder, base = os.path.split(os.path.abspath(name))
    pattern = re.compile(re.escape(f".{base[:120]}.") + r"(\d+)\.[0-9a-f]{8}\.tmp\.reserve")
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            m = pattern.fullmatch(entry.name)
            if m is None or int(m.group(1)) == os.getpid():
                continue
            try:
                os.kill(int(m.group(1)), 0)
            except ProcessLookupError:
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)
            except (OSError, OverflowError):  # alive but not ours (EPERM), or no such pid at all
                continue


class SpaceReserve:
    """Room kept on a file system for a file written later: a preallocated (:func:`os.posix_fallocate`) hidden file
    beside it, of the name pattern of :data:`~sb3_r2.common.files.TEMP_NAME`, removed by :meth:`release` (also when
    the process ends normally), just before the file is written.

    :param path: the file the room is for (the reserve sits in its folder).
    :param size: bytes to keep.
    :raises ValueError: one line, when the room is not there.
    """

    def __init__(self, path: str | os.PathLike, size: int) -> None:
        from sb3_r2.common.files import _create_temp

        name = os.fspath(path) + ".reserve"
        _remove_stale(name)
        fd, self.path = _create_temp(name)
        atexit.register(self.release)  # an error or a signal on the way out: the room is not left taken
        try:
            os.posix_fallocate(fd, 0, max(int(size), 1))
        except OSError as e:
            os.close(fd)
            os.unlink(self.path)
            if e.errno in (errno.EOPNOTSUPP, errno.EINVAL):  # a file system that cannot preallocate: no room kept
                self.path = None
                return
            raise ValueError(
                f"cannot keep {math.ceil(size / _MIB)} MiB for {os.fspath(path)} ({e.strerror}): free some space or write "
                "elsewhere"
            ) from None
        os.close(fd)

    def release(self) -> None:
        """Give the room back (idempotent)."""
        if self.path is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            self.path = None

    def __enter__(self) -> SpaceReserve:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

"""Writing files whole or not at all, and checking before any work that they can be written.

Every file sb3-r2 writes (models, replay ``D``, checkpoints, instances, solutions, records) goes through
:func:`atomic_write` or :func:`atomic_path`: the data fills a temporary file in the target's folder, is
flushed to disk, and then ``os.replace``\\ s the target, so a reader (or a run killed at any moment) sees the
old file or the new one, never half of one. Only regular files are replaced: a target that is a device, a FIFO
or a socket (or a symbolic link to one) is refused, since the rename would put a plain file in its place (as root,
``--out /dev/null`` would have destroyed ``/dev/null``). Light on purpose (standard library only): the envs use it too.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "TEMP_NAME",
    "atomic_path",
    "atomic_write",
    "check_input_file",
    "check_writable",
    "check_writable_folder",
    "file_kind",
    "remove_stale_temps",
    "write_json_atomic",
]

#: the names of the temporary files written here (``.NAME.PID.TOKEN.tmpSUFFIX``), to find those a kill left
TEMP_NAME = re.compile(r"\..+\.\d+\.[0-9a-f]{8}\.tmp(\.[^.]*)?")


def _create_temp(path: str) -> tuple[int, str]:
    """Create a fresh temporary file beside ``path``: a fixed name such as ``path.tmp`` could be a file of the
    user's, and two writers would share it. It keeps ``path``'s suffix, because some writers (SB3's ``save``,
    :func:`numpy.savez`) add theirs to a name without it."""
    folder, name = os.path.split(path)
    suffix = os.path.splitext(name)[1]
    while True:
        tmp = os.path.join(folder, f".{name[:120]}.{os.getpid()}.{secrets.token_hex(4)}.tmp{suffix}")  # TEMP_NAME
        try:  # 0o666 less the umask, as open() would give the file itself (mkstemp's files are private)
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0: only whether it exists
    except (ProcessLookupError, OverflowError):  # gone, or no pid at all
        return False
    except OSError:  # e.g. another user's process: it exists
        return True
    return True


def remove_stale_temps(path: str) -> list[str]:
    """Remove the temporary files of writes of ``path`` that a kill left (``.NAME.PID.TOKEN.tmpSUFFIX`` whose
    process is gone); those of a live process, this one included, are another write in progress and stay.

    :return: the files removed.
    """
    folder, name = os.path.split(path)
    pattern = re.compile(re.escape(f".{name[:120]}.") + r"(\d+)\.[0-9a-f]{8}\.tmp" + re.escape(os.path.splitext(name)[1]))
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder or "."):
            m = pattern.fullmatch(entry.name)
            if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)
                    removed.append(entry.path)
    return removed


def _fsync_folder(folder: str) -> None:
    with contextlib.suppress(OSError, AttributeError):  # makes the rename itself durable where the OS allows it
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, in words (``"a FIFO"``), for messages refusing one."""
    for test, name in (
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "a special file"


def check_input_file(path: str | os.PathLike, what: str) -> None:
    """Refuse to read ``path`` unless it is a regular file (symbolic links followed): a FIFO would block the read
    and a device might never end it.

    :param what: what the file should be, for the messages (``"model"``).
    :raises FileNotFoundError: ``"WHAT file PATH not found"``.
    :raises ValueError: one line, when it is a folder or not a regular file.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} file {os.fspath(path)} not found") from None
    if stat.S_ISDIR(mode):
        raise ValueError(f"{what} {os.fspath(path)} is a folder, not a {what} file")
    if not stat.S_ISREG(mode):
        raise ValueError(f"{what} {os.fspath(path)} is not a regular file ({file_kind(mode)})")


def _check_regular(path: str | os.PathLike) -> None:
    """Refuse ``path`` when it exists and is not a regular file, its symbolic links followed.

    :raises ValueError: one line, ``"PATH is not a regular file (...)"``.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError:  # missing (created by the write), or an error the write itself reports better
        return
    if not stat.S_ISREG(mode):
        link = f"a link to {os.path.realpath(path)}, " if os.path.islink(path) else ""
        raise ValueError(f"{os.fspath(path)} is not a regular file ({link}{file_kind(mode)}): it would be replaced by one")


def _target(path: str | os.PathLike) -> str:
    """The file a write of ``path`` replaces, refused unless it is a regular file (or does not exist yet)."""
    path = os.fspath(path)
    _check_regular(path)
    # as open() does, a symbolic link is written through: its target is replaced, not the link
    return os.path.realpath(path) if os.path.islink(path) else path


def _naming(e: OSError, target: str, tmp: str) -> OSError:
    """``e`` (e.g. a full disk while a writer fills the temporary file) naming the file being written, when it
    names none or only the temporary file, so a one-line message can say which output failed."""
    if e.errno is None or (e.filename is not None and os.fspath(e.filename) != tmp):
        return e
    return OSError(e.errno, e.strerror, target)  # the subclass of the errno, as e's


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path in ``path``'s folder for a writer that takes a path (``model.save``, ``np.savez``),
    renamed onto ``path`` when the block succeeds and removed when it fails (also on Ctrl-C).

    :param path: the file to write.
    :raises ValueError: if ``path`` exists and is not a regular file (before the block runs).
    """
    target = _target(path)
    fd, tmp = _create_temp(target)
    os.close(fd)
    try:
        yield Path(tmp)
        # on disk before the rename makes it the file: a power cut should not leave an empty one
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        _check_regular(target)  # again: it may have become one while the data was written
        os.replace(tmp, target)
    except OSError as e:
        named = _naming(e, target, tmp)
        if named is e:
            raise
        raise named from e
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    _fsync_folder(os.path.dirname(target) or ".")
    remove_stale_temps(target)  # those of an earlier write of it that a kill cut short


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` whole or not at all: ``write(f)`` fills a temporary binary file in the same folder,
    which then replaces ``path``; on any error the temporary file is removed and ``path`` is untouched.

    The file gets the permissions a plain ``open(path, "wb")`` would give (``0o666`` less the umask).

    :raises ValueError: if ``path`` exists and is not a regular file (``write`` is not called).
    """
    target = _target(path)
    fd, tmp = _create_temp(target)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        _check_regular(target)  # again: it may have become one while the data was written
        os.replace(tmp, target)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        named = _naming(e, target, tmp) if isinstance(e, OSError) else e
        if named is e:
            raise
        raise named from e
    _fsync_folder(os.path.dirname(target) or ".")
    remove_stale_temps(target)


def write_json_atomic(path: str | os.PathLike, data: Any, *, indent: int | None = None, trailing: str = "") -> None:
    """Write ``data`` as JSON to ``path`` (its folder is made if missing) with :func:`atomic_write`.

    :param trailing: text after the JSON (e.g. ``"\\n"`` for a JSON-lines file's first line).
    :raises ValueError: if ``data`` holds ``NaN`` or an infinity (not JSON), or ``path`` exists and is not a
        regular file.
    """
    text = json.dumps(data, indent=indent, allow_nan=False) + trailing  # before the file is touched
    folder = os.path.dirname(os.fspath(path))
    if folder:
        os.makedirs(folder, exist_ok=True)
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def check_writable(path: str | os.PathLike) -> None:
    """Check, before any work is done, that :func:`atomic_write` can write ``path``: it is not a folder, nor
    anything else that exists and is not a regular file (a device, a FIFO: it would be replaced by a plain file),
    and its folder is a folder (made if missing) where the temporary file, and a file of that name, can be created
    and removed.

    :raises ValueError: one line saying why not.
    """
    p = os.fspath(path)
    if not p:
        raise ValueError("the output path is empty")
    if os.path.isdir(p):
        raise ValueError(f"{p} is a folder, not a file")
    _check_regular(p)
    folder = os.path.dirname(os.path.abspath(p))
    up = folder
    while not os.path.lexists(up):
        up = os.path.dirname(up)
    if not os.path.isdir(up):
        raise ValueError(f"cannot write {p}: {up} is not a folder")
    try:
        os.makedirs(folder, exist_ok=True)
        # os.access is not enough (root, ACLs, read-only mounts): try what the write will do
        fd, tmp = _create_temp(os.path.join(folder, os.path.basename(p)))
        os.close(fd)
        os.remove(tmp)
        if not os.path.lexists(p):  # the name itself, e.g. one longer than the file system allows
            os.close(os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            os.remove(p)
    except OSError as e:
        raise ValueError(f"cannot write {p} ({e.strerror or e})") from None


def check_writable_folder(folder: str | os.PathLike) -> None:
    """Make ``folder`` (and its parents) if needed and check that a file can be created in it.

    :raises ValueError: one line naming the folder, when it cannot be made or written.
    """
    folder = Path(folder)
    if os.path.lexists(folder) and not os.path.isdir(folder):  # os.path does not raise on a name too long to stat
        raise ValueError(f"cannot write to {folder}: it is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = _create_temp(str(folder / "write-test"))
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ValueError(f"cannot write to {folder}: {e.strerror or e}") from None

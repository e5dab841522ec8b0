"""The JSON-lines file a run in progress appends its solutions to, one fsynced line per instance, so that a run
killed at any moment keeps every instance finished before (format: :mod:`sb3_r2.envs.instances`).

Its first line names the run that writes it (``{"format": "sb3-r2/partial-solutions@1", "run": {...}}``);
:func:`open_appended_solutions` resumes only a file whose header names the same run.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import stat
from collections.abc import Callable
from typing import Any

from sb3_r2.common.files import file_kind, write_json_atomic
from sb3_r2.envs.instances import PARTIAL_FORMAT, Solution, _fail, _parse_solution, _short, solution_record

__all__ = ["append_record", "append_solution", "load_appended_solutions", "open_appended_solutions"]


def _append_line(path: str | os.PathLike, record: dict[str, Any]) -> None:
    """Append ``record`` as one line, whole or not at all: a write that fails midway (a full disk) is cut back, so no
    torn line is left for the next append to continue.

    :raises OSError: as the write failed, naming ``path``.
    """
    line = (json.dumps(record, allow_nan=False) + "\n").encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        start = os.fstat(fd).st_size
        try:
            done = 0
            while done < len(line):
                done += os.write(fd, line[done:])
            os.fsync(fd)
        except BaseException as e:  # also Ctrl-C between two writes
            with contextlib.suppress(OSError):
                os.ftruncate(fd, start)
            if isinstance(e, OSError) and e.filename is None:
                raise OSError(e.errno, e.strerror, os.fspath(path)) from None
            raise
    finally:
        os.close(fd)


def append_solution(path: str | os.PathLike, s: Solution) -> None:
    """Append ``s`` as one JSON line to ``path`` and flush it to disk, so that a run killed at any moment keeps
    every instance finished before (:func:`load_appended_solutions` reads them back)."""
    _append_line(path, solution_record(s))


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number a solution can hold")


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):  # 1e400
        raise ValueError(f"{text} is out of range")
    return v


def _loads_finite(line: bytes) -> Any:
    """``json.loads``, refusing ``NaN``, ``Infinity`` and numbers that overflow to them: Python's json reads them,
    but a kept solution holding one would be written back as a file that is not JSON."""
    return json.loads(line, parse_constant=_no_constant, parse_float=_finite_float)


def _read_appended(path: str | os.PathLike) -> tuple[dict[str, Any] | None, list[tuple[int, Any]]]:
    """The header and the ``(line index, record)`` of every complete line of ``path``; a torn last line is cut
    from the file, so the next append starts a fresh line."""
    if not os.path.exists(path):
        return None, []
    mode = os.stat(path).st_mode
    if not stat.S_ISREG(mode):  # a FIFO would block the read, a device never end it
        raise _fail(path, "", f"not a regular file ({file_kind(mode)})")
    with open(path, "rb") as f:
        data = f.read()
    lines = data.split(b"\n")
    records, good = [], 0
    for k, line in enumerate(lines):
        last = k == len(lines) - 1  # no newline after it: its write may have been interrupted
        if line.strip():
            try:
                rec = _loads_finite(line)
            except (ValueError, UnicodeDecodeError, RecursionError) as e:
                if last:
                    break
                why = "" if isinstance(e, json.JSONDecodeError) else f" ({_short(str(e)) if str(e) else 'nested too deeply'})"
                raise _fail(path, f"line {k + 1}", f"is not JSON{why}") from None
            if last:
                break  # complete but without its newline: solved again rather than trusted
            records.append((k, rec))
        good += len(line) + 1
    if good < len(data):
        with open(path, "r+b") as f:
            f.truncate(good)
    header = None
    if records and isinstance(records[0][1], dict) and records[0][1].get("format") == PARTIAL_FORMAT:
        header = records.pop(0)[1]
        if not isinstance(header.get("run"), dict):
            raise _fail(path, "line 1", "needs a 'run' object")
    return header, records


def load_appended_solutions(path: str | os.PathLike, dim: int) -> list[Solution]:
    """The solutions :func:`append_solution` wrote to ``path`` (none when it does not exist), without its header
    line. A last line cut off by a kill mid-write is dropped (its instance is solved again) and cut from the
    file, so the next append starts a fresh line; a malformed line before it is an error.

    :raises InstanceFileError: on a malformed line that is not the last.
    """
    return [_parse_solution(rec, dim, k, path) for k, rec in _read_appended(path)[1]]


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in d.items():
        if isinstance(value, dict) and value:
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def append_record(path: str | os.PathLike, record: dict[str, Any]) -> None:
    """:func:`append_solution` of a record already made (a TSP solution's,
    :func:`~sb3_r2.envs.tsp.instances.tsp_solution_record`)."""
    _append_line(path, record)


def open_appended_solutions(
    path: str | os.PathLike,
    dim: int,
    run: dict[str, Any],
    *,
    parse: Callable[[Any, int, str | os.PathLike], Any] | None = None,
) -> list[Any]:
    """Open ``path`` for a run described by ``run`` (what decides its packings, e.g. method and options): the
    solutions already there, after checking that its header names the same run. A new or empty file gets the
    header, and so does one holding only a header (a run that failed before its first solution keeps nothing a
    corrected rerun would have to match). A file holding solutions without a header is refused: nothing says which
    run wrote them (another method's appends would be kept under this one's name).

    :param parse: ``parse(record, line index, path)`` reads a solution line (default: a packing of ``dim``; the TSP
        runner's reads tours).
    :raises InstanceFileError: if the file was written by another run, has no header, or on a malformed line.
    """
    run = json.loads(json.dumps(run, default=str, allow_nan=False))  # as it reads back: tuples become lists
    header, records = _read_appended(path)
    if not records:  # nothing to keep: whatever run wrote the header, this one starts the file afresh
        write_json_atomic(path, {"format": PARTIAL_FORMAT, "run": run}, trailing="\n")
        return []
    if header is None:
        why = "is a solution, not the header naming the run that wrote the file: its solutions cannot be trusted, remove it"
        raise _fail(path, "line 1", why)
    if header["run"] != run:
        theirs, ours = _flat(header["run"]), _flat(run)
        diff = [
            f"{key} {json.dumps(theirs.get(key))} there, {json.dumps(ours.get(key))} here"
            for key in sorted(set(theirs) | set(ours))
            if theirs.get(key) != ours.get(key)
        ]
        raise _fail(path, "header", f"was written by another run ({'; '.join(diff)}): rerun with its settings or remove it")
    if parse is not None:
        return [parse(rec, k, path) for k, rec in records]
    return [_parse_solution(rec, dim, k, path) for k, rec in records]

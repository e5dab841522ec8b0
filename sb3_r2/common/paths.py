"""Comparing the paths a run writes (and reads) before it starts, so that one output never replaces another.

``train --save m.npz --save-replay m.npz`` would write the model and then replace it with the replay; a ``--save``
inside the checkpoint folder would sit among the files clean-up removes. These checks compare the paths as they
will be written (suffixes added), through symbolic links (:func:`os.path.realpath`) and, for files that exist,
hard links (:func:`os.path.samefile`). Standard library only.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

__all__ = ["check_apart", "is_inside", "same_path"]

PathLike = str | os.PathLike


def same_path(a: PathLike, b: PathLike) -> bool:
    """Whether ``a`` and ``b`` name one file or folder: the same path once symbolic links are resolved, or (both
    existing) one file under two names."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist yet
        return False


def is_inside(path: PathLike, folder: PathLike) -> bool:
    """Whether ``path`` lies within ``folder`` (at any depth; not ``folder`` itself), symbolic links resolved."""
    p, f = os.path.realpath(path), os.path.realpath(folder)
    return os.path.commonpath([p, f]) == f and p != f


def check_apart(
    outputs: Sequence[tuple[str, PathLike]],
    inputs: Sequence[tuple[str, PathLike]] = (),
    *,
    may_replace: Sequence[tuple[str, str]] = (),
) -> None:
    """Refuse two outputs that are one path, and an output that is one of the inputs.

    :param outputs: ``(what, path)`` of everything the run writes, as it will be written (e.g. ``("--save", "m.zip")``).
    :param inputs: ``(what, path)`` of files the run reads.
    :param may_replace: ``(output what, input what)`` pairs where writing over the input is the intended use
        (``("--save", "--resume")``: a model continued in place).
    :raises ValueError: one line naming both.
    """
    for k, (what_a, a) in enumerate(outputs):
        for what_b, b in outputs[k + 1 :]:
            if same_path(a, b):
                raise ValueError(
                    f"{what_a} {os.fspath(a)} and {what_b} {os.fspath(b)} are one path: one would replace the other, "
                    "choose distinct paths"
                )
        for what_b, b in inputs:
            if (what_a, what_b) not in may_replace and same_path(a, b):
                raise ValueError(
                    f"{what_a} {os.fspath(a)} is {what_b} {os.fspath(b)}, which it would overwrite: choose another path"
                )

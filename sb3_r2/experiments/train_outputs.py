"""What ``sb3-r2 train`` checks of its outputs before training, and its final save on a full disk.

Before training: no output path is another, nor a file the run reads, nor (with checkpoints) inside the checkpoint
folder (:func:`check_apart`), and each file system written to has room for one checkpoint set and the final files
(:func:`check_space`; a run without checkpoints keeps that room until its final save). A checkpoint that finds the
disk full stops training (:func:`learn_or_disk_full`), and :func:`save_final` writes the model as it is, or says in
one line what was lost and what is kept.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from sb3_r2.common.checkpoint import TrainingCheckpoint
from sb3_r2.common.disk_space import (
    DiskFullError,
    SpaceReserve,
    check_free_space,
    disk_full_message,
    is_disk_full,
    model_bytes_bound,
    replay_bytes_bound,
)
from sb3_r2.common.files import atomic_path
from sb3_r2.common.paths import check_apart as check_paths_apart
from sb3_r2.common.paths import is_inside, same_path

__all__ = ["check_apart", "check_space", "learn_or_disk_full", "save_final"]


def check_apart(args: argparse.Namespace, save: Path, ckpt_dir: Path, replay: Path | None) -> None:
    """Before any folder is made: no output of the run is another (as written, suffixes added: ``--save m.npz
    --save-replay m.npz`` would replace the model with the replay), nor a file it reads (but ``--save`` may replace
    ``--resume`` or ``--init-model``, and ``--save-replay`` ``--load-replay``: a run continued in place), and, when
    the run keeps a checkpoint, ``--save`` and ``--save-replay`` are not inside the checkpoint folder.

    :param save: the model file as written (``.zip`` added); ``replay``: ``--save-replay``'s (``.npz`` added).
    :raises ValueError: one line naming both paths.
    """
    resume_file = args.resume is not None and os.path.isfile(args.resume)
    uses_ckpt = bool(args.checkpoint_every) or (
        args.resume is not None and os.path.isdir(args.resume) and same_path(args.resume, ckpt_dir)
    )
    files = [("--save", save)] + ([("--save-replay", replay)] if replay is not None else [])
    outputs: list[tuple[str, str | os.PathLike]] = list(files)
    if uses_ckpt or args.checkpoint_dir:
        outputs.append(("--checkpoint-dir" if args.checkpoint_dir else "the checkpoint folder", ckpt_dir))
    if args.tensorboard_log or args.wandb:
        tb_flag = "--tensorboard-log" if args.tensorboard_log else "the wandb tensorboard folder"
        outputs.append((tb_flag, args.tensorboard_log or "runs"))
    if args.wandb:
        outputs.append(("the wandb model folder", "models"))
    inputs = [
        (flag, given)
        for flag, given in (
            ("--resume", args.resume if resume_file else None),
            ("--load-replay", args.load_replay),
            ("--init-model", args.init_model),
            ("--eval-instances", args.eval_instances),
        )
        if given
    ]
    may_replace = (("--save", "--resume"), ("--save", "--init-model"), ("--save-replay", "--load-replay"))
    check_paths_apart(outputs, inputs, may_replace=may_replace)
    for flag, path in files if uses_ckpt else ():
        if is_inside(path, ckpt_dir):
            raise ValueError(
                f"{flag} {path} is inside the checkpoint folder {ckpt_dir}, which the run removes when it ends: "
                "write it elsewhere, or pass another --checkpoint-dir"
            )


def check_space(args: argparse.Namespace, model: Any, save: Path, ckpt_dir: Path, replay: Path | None) -> list[SpaceReserve]:
    """Before training: room for one checkpoint set and the final files on each file system they go to (upper bounds,
    :mod:`sb3_r2.common.disk_space`). A run without checkpoints keeps the final files' room until it writes them
    (:class:`~sb3_r2.common.disk_space.SpaceReserve`): nothing else would hold its training if that save failed.

    :return: the reserves, for :func:`save_final` to give back just before it writes.
    :raises ValueError: one line, when a file system has not enough room.
    """
    model_b, replay_b = model_bytes_bound(model), replay_bytes_bound(model)
    final = [(save, model_b, "the model")] + ([(replay, replay_b, "the replay")] if replay is not None else [])
    checkpoints = [(ckpt_dir, model_b + replay_b, "one checkpoint set")] if args.checkpoint_every else []
    check_free_space([*final, *checkpoints])
    return [] if args.checkpoint_every else [SpaceReserve(path, size) for path, size, _ in final]


def learn_or_disk_full(model: Any, *args: Any, **kwargs: Any) -> OSError | None:
    """``model.learn(*args, **kwargs)``; a write that finds the disk full (a checkpoint, the logs) stops it and is
    returned. The checkpoint before it is whole: each of its files was written aside, then renamed.

    :raises OSError: any other.
    """
    try:
        model.learn(*args, **kwargs)
    except OSError as e:
        if not is_disk_full(e):
            raise
        return e
    return None


def save_final(
    model: Any,
    save: Path,
    replay: Path | None,
    *,
    reserves: list[SpaceReserve],
    full: OSError | None,
    checkpoint: TrainingCheckpoint,
) -> None:
    """Write the model (and ``replay``) once training is over, in the room the ``reserves`` kept; after a disk-full
    stop (``full``), say so in one line on stderr.

    :raises DiskFullError: the line of a save that found no room: what is kept for ``--resume``, or that with no
        checkpoint the run's training is lost.
    """
    for reserve in reserves:
        reserve.release()
    try:
        with atomic_path(save) as tmp:
            model.save(tmp)
        if replay is not None:
            with atomic_path(replay) as tmp:
                model.save_replay_buffer(tmp)
    except OSError as e:
        if not is_disk_full(e):
            raise
        what = disk_full_message(full or e) + ("" if full is None else f", nor {disk_full_message(e)}")
        if checkpoint.exists():
            line = f"{what}: continue exactly from the last completed iteration with --resume {checkpoint.folder}"
        else:
            line = f"{what}: the model was not written, and with no checkpoint this run's training is lost"
        raise DiskFullError(line, e.errno) from None
    if full is not None:
        print(f"sb3-r2 train: error: {disk_full_message(full)}: stopped, and saved the model as it is", file=sys.stderr)

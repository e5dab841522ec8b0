"""Resumable training checkpoints (model, replay ``D`` and a JSON progress record).

A checkpoint is a folder holding one complete set of files per iteration boundary, ``iter-K.zip`` (the
model: network, Adam state, settings, counters, ranked-reward buffer and the random states of
:attr:`~sb3_r2.r2zero.R2Zero._resume_state`) and ``iter-K.replay.npz`` (``D``), and ``progress.json``,
which names the set to resume from. Each file is written to a temporary name in the same folder and
renamed (:func:`os.replace`) into place, and ``progress.json`` is replaced only once the set it names is
complete, so a kill at any moment leaves either the previous checkpoint or the new one, never a mix.
Older sets are removed after ``progress.json`` moved on.

The folder may hold files of the user's (``--checkpoint-dir runs``): clean-up removes only what the run wrote.
:data:`MANIFEST_NAME` lists the sets written, and is extended *before* a set is written, so a kill mid-set leaves
no file of ours unlisted; only names of the sets' own pattern (``iter-NNNNNN.zip``, ``iter-NNNNNN.replay.npz``)
are ever taken from it or from ``progress.json``, so a crafted manifest cannot point at anything else.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sb3_r2.common.files import TEMP_NAME, atomic_path, write_json_atomic

__all__ = [
    "CHECKPOINT_FORMAT",
    "MANIFEST_NAME",
    "IterationCheckpoint",
    "TrainingCheckpoint",
]

#: version of ``progress.json``; a checkpoint of another format is refused.
CHECKPOINT_FORMAT = 1
#: the record, in the checkpoint folder, of the set files the run wrote there (what clean-up may remove)
MANIFEST_NAME = "sb3-r2-files.json"
#: the names of a checkpoint set's files
_SET_NAME = re.compile(r"iter-\d{6,}\.(zip|replay\.npz)")
#: the temporary files (:data:`~sb3_r2.common.files.TEMP_NAME`) of the checkpoint's own files, which a kill can leave
_OUR_TEMP = re.compile(r"\.(iter-\d{6,}\.(zip|replay\.npz)|progress\.json|" + re.escape(MANIFEST_NAME) + r")\..+")


class TrainingCheckpoint:
    """The checkpoint folder of one training run (see the module docstring for its layout).

    :param folder: the folder (made on the first :meth:`write`).
    """

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)

    @property
    def progress_path(self) -> Path:
        return self.folder / "progress.json"

    def exists(self) -> bool:
        return self.progress_path.is_file()

    def read(self) -> dict[str, Any]:
        """The progress record: ``format``, ``iteration``, ``num_timesteps``, ``model``, ``replay``, plus what
        the caller stored in ``extra`` (paths are relative to the folder).

        :raises ValueError: no checkpoint here, or not one this version writes.
        """
        try:
            record = json.loads(self.progress_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"{self.folder} holds no training checkpoint (no progress.json)") from None
        except (OSError, ValueError) as e:
            raise ValueError(f"{self.progress_path} is not a checkpoint record: {e}") from None
        if not isinstance(record, dict) or record.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{self.progress_path} is not a checkpoint record of format {CHECKPOINT_FORMAT}")
        for key in ("model", "replay"):
            name = record.get(key)
            # the record names files in this folder only: a crafted record must not point elsewhere
            if not isinstance(name, str) or Path(name).name != name or not (self.folder / name).is_file():
                raise ValueError(f"{self.progress_path}: its {key} file {name!r} is missing")
        return record

    def write(self, model: Any, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Write ``model`` (``model.save``) and its replay ``D`` (``model.save_replay_buffer``), then the record.

        Call it at an iteration boundary (e.g. from :class:`IterationCheckpoint`): a run resumed from there
        continues exactly as the uninterrupted one.

        :param model: an :class:`~sb3_r2.r2zero.R2Zero`.
        :param extra: JSON-able fields stored in the record (settings, time spent ...).
        :return: the record written.
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        it = int(model._iteration)
        stem = f"iter-{it:06d}"
        model_name, replay_name = f"{stem}.zip", f"{stem}.replay.npz"
        new = {model_name, replay_name}
        before = self._written()
        self._write_manifest(before | new)  # listed before they exist: a kill mid-set leaves no file of ours unlisted
        with atomic_path(self.folder / model_name) as tmp:
            model.save(tmp)
        with atomic_path(self.folder / replay_name) as tmp:
            model.save_replay_buffer(tmp)
        record = {
            **(extra or {}),
            "format": CHECKPOINT_FORMAT,
            "iteration": it,
            "num_timesteps": int(model.num_timesteps),
            "games": int(model._episode_num),
            "model": model_name,
            "replay": replay_name,
        }
        write_json_atomic(self.progress_path, record, indent=1)
        # older sets, and temporary files a kill left behind (one writer per folder: none is in use now)
        for old in (*(self.folder / name for name in before - new), *self._debris()):
            old.unlink(missing_ok=True)
        self._write_manifest(new)
        return record

    def load(self, cls: Any, env: Any, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """The model of the checkpoint with its replay ``D``, and the record.

        :param cls: the algorithm class (:class:`~sb3_r2.r2zero.R2Zero`).
        :param env: the env to train on.
        :param kwargs: passed to ``cls.load`` (``device``, ``verbose`` ...).
        """
        record = self.read()
        model = cls.load(self.folder / record["model"], env=env, **kwargs)
        model.load_replay_buffer(self.folder / record["replay"])
        return model, record

    @property
    def manifest_path(self) -> Path:
        return self.folder / MANIFEST_NAME

    def _names_in(self, path: Path, keys: tuple[str, ...]) -> set[str]:
        """The set file names that the JSON object in ``path`` holds under ``keys`` (a list under ``"files"``), of
        the sets' own pattern only; none when the file is missing or unreadable (nothing is removed on its word)."""
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError):
            return set()
        if not isinstance(data, dict):
            return set()
        listed = data.get("files") if "files" in keys else None
        names = [*(listed if isinstance(listed, list) else []), *(data.get(key) for key in keys if key != "files")]
        return {n for n in names if isinstance(n, str) and _SET_NAME.fullmatch(n)}

    def _written(self) -> set[str]:
        """The set files this folder's runs wrote: those the manifest lists, and those ``progress.json`` names (a
        checkpoint written before the manifest existed)."""
        return self._names_in(self.manifest_path, ("files",)) | self._names_in(self.progress_path, ("model", "replay"))

    def _write_manifest(self, names: set[str]) -> None:
        write_json_atomic(self.manifest_path, {"format": CHECKPOINT_FORMAT, "files": sorted(names)}, indent=1)

    def _debris(self) -> list[Path]:
        """Temporary files of :func:`atomic_path` for the checkpoint's own files that a kill left in the folder."""
        return [p for p in self.folder.glob(".*.tmp*") if TEMP_NAME.fullmatch(p.name) and _OUR_TEMP.fullmatch(p.name)]

    def remove(self) -> None:
        """Delete the files the run wrote in the folder (the sets of :meth:`_written`, the record and the manifest),
        and the folder when nothing else is left in it (once the run's final model is written)."""
        for p in (*(self.folder / name for name in self._written()), *self._debris(), self.progress_path, self.manifest_path):
            p.unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # not empty: something else lives there, leave it
            self.folder.rmdir()


class IterationCheckpoint(BaseCallback):
    """Call ``write(model)`` after every ``every``-th iteration of :meth:`~sb3_r2.r2zero.R2Zero.learn`.

    It runs at the next iteration's ``on_rollout_start``, i.e. after the update, when the model, ``D`` and
    every random state sit exactly at an iteration boundary (nothing of the next iteration has run yet).
    The first ``on_rollout_start`` of a ``learn`` call is skipped: nothing is new since the start (or the
    checkpoint it resumed from).

    :param write: called with the model, e.g. ``lambda m: checkpoint.write(m, extra)``.
    :param every: iterations between checkpoints, ``>= 1``.
    """

    def __init__(self, write: Callable[[Any], Any], every: int = 1) -> None:
        super().__init__()
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        self.write, self.every = write, every
        self._first = True
        self.n_written = 0

    def _on_rollout_start(self) -> None:
        if self._first:
            self._first = False
            return
        if self.model._iteration % self.every == 0:
            self.write(self.model)
            self.n_written += 1

    def _on_step(self) -> bool:
        return True

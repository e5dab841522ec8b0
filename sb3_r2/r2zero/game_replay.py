"""The replay ``D`` of Algorithm 1 (the R2 paper, Laterre et al. 2018), and its pickle-free file format.

:meth:`GameReplay.save` writes an ``.npz`` of plain arrays; :meth:`GameReplay.load` reads it with
``allow_pickle=False`` and checks every array, so a replay file handed to us never runs code; the arrays' headers
are checked first (:func:`check_npz_headers`), so a crafted one cannot make it allocate more than the file holds.
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from collections import deque
from collections.abc import Sequence
from typing import IO, Any

import numpy as np

from sb3_r2.common.files import atomic_write
from sb3_r2.common.serialization import UnsafeFileError

__all__ = ["MAX_REPLAY_BYTES", "REPLAY_FORMAT", "GameReplay", "check_npz_headers", "is_pickle"]

#: Version of the replay file written by :meth:`GameReplay.save`.
REPLAY_FORMAT = 1
#: Most bytes the arrays of a replay file may hold when the caller gives no bound of its own (a model gives the one
#: of its settings, :func:`~sb3_r2.r2zero.file_bounds.replay_bytes_bound`).
MAX_REPLAY_BYTES = 4 * 2**30
#: Arrays of a replay file and their dtype kinds.
_REPLAY_DTYPES = {
    "format": "i",
    "max_games": "i",
    "game_moves": "i",
    "z": "f",
    "move_candidates": "i",
    "actions": "f",
    "masks": "b",
    "pis": "f",
}


class GameReplay:
    """The replay ``D`` of Algorithm 1: ``(s, pi, z)`` of every move of the last ``max_games`` games.

    Observations are stored trimmed to their valid candidates (ragged), so memory stays small; mini-batches
    are padded to their own longest candidate set.

    :param max_games: games kept (the paper: 500); the oldest game is dropped first.
    """

    def __init__(self, max_games: int) -> None:
        self.max_games = int(max_games)
        self.games: deque[tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], float]] = deque(maxlen=self.max_games)
        # per game in self.games, its per-move item features (N, Fi), or None: kept for networks that read the items
        self.items: deque[list[np.ndarray] | None] = deque(maxlen=self.max_games)

    def add_game(
        self,
        actions: list[np.ndarray],
        masks: list[np.ndarray],
        pis: list[np.ndarray],
        z: float,
        *,
        items: list[np.ndarray] | None = None,
    ) -> None:
        """:param actions: per move, candidate features ``(m_t, F)``.
        :param masks: per move, ``(m_t,)`` bool.
        :param pis: per move, MCTS policy ``(m_t,)``.
        :param z: the game's ranked reward.
        :param items: per move, the item features ``(N, Fi)`` (``obs["item_features"]``), for a network that reads
            them (:class:`~sb3_r2.r2zero.attention.AttentionSetPolicy`); all games of a replay have them or none.
        :raises ValueError: ``items`` given for some games only, or not one per move.
        """
        if self.games and (items is None) != (self.items[-1] is None):
            raise ValueError("a replay holds the item features of every game or of none")
        if items is not None and len(items) != len(actions):
            raise ValueError(f"{len(items)} item arrays for {len(actions)} moves")
        self.games.append((actions, masks, pis, float(z)))
        self.items.append(items)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # a replay pickled by a version without item features (read only with trust_pickle)
        self.__dict__.update(state)
        if "items" not in state:
            self.items = deque([None] * len(self.games), maxlen=self.max_games)

    def __len__(self) -> int:
        return sum(len(g[0]) for g in self.games)

    @property
    def n_games(self) -> int:
        return len(self.games)

    @property
    def has_items(self) -> bool:
        """Whether the games carry item features (then :meth:`flat` gives 5-tuples)."""
        return bool(self.items) and self.items[-1] is not None

    def flat(self) -> list[tuple[Any, ...]]:
        """All stored samples ``(actions, mask, pi, z)``, oldest first; ``(actions, mask, pi, z, items)`` when the
        replay holds item features."""
        if self.has_items:
            return [
                (a, m, p, g[3], it) for g, its in zip(self.games, self.items) for a, m, p, it in zip(g[0], g[1], g[2], its)
            ]
        return [(a, m, p, g[3]) for g in self.games for a, m, p in zip(g[0], g[1], g[2])]

    def save(self, file: str | os.PathLike | IO[bytes]) -> None:
        """Write ``D`` as an ``.npz`` of plain arrays (no pickle): the moves' ragged arrays concatenated,
        with the moves per game, the candidates per move and each game's ``z``. A path is written atomically."""
        feats = [a for g in self.games for a in g[0]]
        masks = [mk for g in self.games for mk in g[1]]
        pis = [p for g in self.games for p in g[2]]
        f = feats[0].shape[1] if feats else 0
        arrays = {
            "format": np.array(REPLAY_FORMAT, np.int64),
            "max_games": np.array(self.max_games, np.int64),
            "game_moves": np.array([len(g[0]) for g in self.games], np.int64),
            "z": np.array([g[3] for g in self.games], np.float64),
            "move_candidates": np.array([len(mk) for mk in masks], np.int64),
            "actions": np.concatenate(feats, dtype=np.float32) if feats else np.zeros((0, f), np.float32),
            "masks": np.concatenate(masks, dtype=bool) if masks else np.zeros(0, bool),
            "pis": np.concatenate(pis, dtype=np.float32) if pis else np.zeros(0, np.float32),
        }
        if self.has_items:  # optional: replays of the paper's network (and older files) have none
            arrays["item_features"] = np.stack([it for its in self.items for it in its]).astype(np.float32)
        if isinstance(file, (str, os.PathLike)):
            atomic_write(file, lambda fh: np.savez(fh, **arrays))
        else:
            np.savez(file, **arrays)

    @classmethod
    def load(cls, file: str | os.PathLike | IO[bytes], *, max_bytes: int | None = None) -> GameReplay:
        """Read a file written by :meth:`save` with ``allow_pickle=False``, checking every array.

        :param max_bytes: most bytes its arrays may hold in all (default :data:`MAX_REPLAY_BYTES`); checked, with
            each array's shape against the bytes it really holds, before any array is read.
        :raises FileNotFoundError: no such file.
        :raises UnsafeFileError: a pickle (e.g. a replay written by an older version), which this never unpickles.
        :raises ValueError: not such a file, or inconsistent arrays.
        """
        src = os.fspath(file) if isinstance(file, (str, os.PathLike)) else "<stream>"
        if isinstance(file, (str, os.PathLike)) and not os.path.isfile(file):
            if not os.path.exists(file):
                raise FileNotFoundError(f"replay file {src} not found")
            raise ValueError(f"{src} is not a file")
        try:
            pickled = is_pickle(file)
        except OSError as e:
            raise ValueError(f"cannot read the replay file {src} ({e.strerror or e})") from None
        if pickled:  # numpy's own message would advise allow_pickle=True or pickle.load()
            raise UnsafeFileError(
                f"{src} is not an R2Zero replay file (.npz) but a pickle (e.g. a replay of an older version): "
                "reading it needs unpickling, which can run code; pass trust_pickle=True (--trust-pickle) "
                "only if you trust this file"
            )
        try:
            check_npz_headers(file, MAX_REPLAY_BYTES if max_bytes is None else max_bytes)
            npz = np.load(file, allow_pickle=False)
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise ValueError("an .npy array, not an .npz archive")
            with npz:
                missing = sorted(set(_REPLAY_DTYPES) - set(npz.files))
                if missing:
                    raise ValueError(f"missing arrays {missing}")
                arr = {k: npz[k] for k in _REPLAY_DTYPES}
                if "item_features" in npz.files:
                    arr["item_features"] = npz["item_features"]
        except FileNotFoundError:
            raise
        except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
            why = str(e)
            if "allow_pickle" in why:  # numpy's hint to unpickle: neither .npz nor .npy, or object arrays in one
                why = "neither an .npz archive nor plain arrays"
            raise ValueError(f"{src} is not an R2Zero replay file (.npz written by save_replay_buffer): {why}") from None
        try:
            return cls._from_arrays(arr)
        except ValueError as e:
            raise ValueError(f"{src}: bad replay file: {e}") from None

    @classmethod
    def _from_arrays(cls, arr: dict[str, np.ndarray]) -> GameReplay:
        for k, kind in _REPLAY_DTYPES.items():
            if arr[k].dtype.kind != kind:
                raise ValueError(f"{k!r} has dtype {arr[k].dtype}")
        shapes = {
            "format": 0,
            "max_games": 0,
            "game_moves": 1,
            "z": 1,
            "move_candidates": 1,
            "actions": 2,
            "masks": 1,
            "pis": 1,
        }
        for k, nd in shapes.items():
            if arr[k].ndim != nd:
                raise ValueError(f"{k!r} has {arr[k].ndim} dimensions, not {nd}")
        if int(arr["format"]) != REPLAY_FORMAT:
            raise ValueError(f"replay format {int(arr['format'])}, this version reads {REPLAY_FORMAT}")
        max_games, moves, m, z = int(arr["max_games"]), arr["game_moves"], arr["move_candidates"], arr["z"]
        if max_games < 1 or len(moves) > max_games:
            raise ValueError(f"{len(moves)} games for max_games={max_games}")
        if len(z) != len(moves) or not np.all(np.isfinite(z)):
            raise ValueError("'z' must hold one finite value per game")
        if np.any(moves < 1) or np.any(m < 1):
            raise ValueError("every game needs a move and every move a candidate")
        if int(moves.sum()) != len(m):
            raise ValueError(f"{int(moves.sum())} moves in the games, {len(m)} in 'move_candidates'")
        n = int(m.sum())
        if not len(arr["actions"]) == len(arr["masks"]) == len(arr["pis"]) == n:
            raise ValueError(
                f"{n} candidates in 'move_candidates', arrays of {len(arr['actions'])}, {len(arr['masks'])}, {len(arr['pis'])}"
            )
        if not (np.all(np.isfinite(arr["actions"])) and np.all(np.isfinite(arr["pis"]))):
            raise ValueError("'actions' and 'pis' must be finite")
        _check_policies(arr["pis"], arr["masks"], m)
        items = arr.get("item_features")
        if items is not None:
            if items.dtype.kind != "f" or items.ndim != 3 or len(items) != len(m) or not np.all(np.isfinite(items)):
                raise ValueError(
                    f"'item_features' must be finite floats (moves {len(m)}, N, Fi), got {items.dtype} {items.shape}"
                )
            items = list(items.astype(np.float32, copy=False))
        buf = cls(max_games)
        cuts = np.cumsum(m)[:-1]
        actions = np.split(arr["actions"].astype(np.float32, copy=False), cuts)
        masks = np.split(arr["masks"], cuts)
        pis = np.split(arr["pis"].astype(np.float32, copy=False), cuts)
        lo = 0
        for n_moves, zz in zip(moves.tolist(), z.tolist()):
            its = None if items is None else items[lo : lo + n_moves]
            buf.add_game(actions[lo : lo + n_moves], masks[lo : lo + n_moves], pis[lo : lo + n_moves], zz, items=its)
            lo += n_moves
        return buf

    @staticmethod
    def collate(samples: Sequence[tuple[Any, ...]]) -> tuple[np.ndarray, ...]:
        """Pad samples into ``actions (b, m, F)``, ``mask (b, m)``, ``pi (b, m)``, ``z (b,)``, and ``items (b, N, Fi)``
        for 5-tuples (padded item rows are zero: not present)."""
        m = max(len(s[1]) for s in samples)
        f = samples[0][0].shape[1]
        b = len(samples)
        actions = np.zeros((b, m, f), np.float32)
        mask = np.zeros((b, m), bool)
        pi = np.zeros((b, m), np.float32)
        z = np.empty(b, np.float32)
        for i, (a, mk, p, zz, *_) in enumerate(samples):
            actions[i, : len(mk)] = a
            mask[i, : len(mk)] = mk
            pi[i, : len(mk)] = p
            z[i] = zz
        if len(samples[0]) < 5:
            return actions, mask, pi, z
        n = max(len(s[4]) for s in samples)
        items = np.zeros((b, n, samples[0][4].shape[1]), np.float32)
        for i, s in enumerate(samples):
            items[i, : len(s[4])] = s[4]
        return actions, mask, pi, z, items


def _check_policies(pis: np.ndarray, masks: np.ndarray, counts: np.ndarray) -> None:
    """Every move's search policy is a distribution over its legal candidates: at least one legal candidate, no
    negative probability, none on an illegal candidate, and a sum of 1 (the cross-entropy target of the loss)."""
    if len(masks) == 0:
        return
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    if not np.all(np.logical_or.reduceat(masks, starts)):
        raise ValueError("a move has no legal candidate (its mask is all false)")
    if np.any(pis < 0):
        raise ValueError("'pis' holds a negative probability")
    if np.any(pis[~masks] > 0):
        raise ValueError("'pis' puts probability on an illegal candidate")
    sums = np.add.reduceat(pis.astype(np.float64), starts)
    if not np.allclose(sums, 1.0, rtol=0, atol=1e-3):
        k = int(np.flatnonzero(~np.isclose(sums, 1.0, rtol=0, atol=1e-3))[0])
        raise ValueError(f"the policy of move {k} sums to {sums[k]:.6g}, not 1")


def check_npz_headers(file: str | os.PathLike | IO[bytes], max_bytes: int) -> None:
    """Read only the header of every ``.npy`` member of an ``.npz``: each array must fit in the bytes its member
    holds, and all of them in ``max_bytes``. A file that is not a zip is left to ``np.load`` (it says what it is).

    :raises ValueError: the first member whose header claims more (its name and shape).
    """
    pos = None if isinstance(file, (str, os.PathLike)) else file.tell()
    try:
        if not zipfile.is_zipfile(file):
            return
        if pos is not None:
            file.seek(pos)
        total = 0
        with zipfile.ZipFile(file) as archive:
            for info in archive.infolist():
                with archive.open(info) as member:
                    fmt = np.lib.format
                    version = fmt.read_magic(member)
                    # versions 2 and 3 share the header layout (3 only allows utf-8 in field names)
                    read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
                    shape, _, dtype = read(member)
                need = math.prod(int(d) for d in shape) * dtype.itemsize
                name = info.filename.removesuffix(".npy")[:60]
                if need > info.file_size:
                    raise ValueError(f"array {name!r} claims shape {shape} ({need} bytes) but holds {info.file_size} bytes")
                total += need
                if total > max_bytes:
                    raise ValueError(f"its arrays would take more than the {max_bytes} bytes a replay of its settings holds")
    finally:
        if pos is not None:
            file.seek(pos)


def is_pickle(path: Any) -> bool:
    """Whether a file starts like a pickle (protocol 2+) rather than an ``.npz`` (zip) archive."""
    if isinstance(path, (str, os.PathLike)):
        with open(path, "rb") as f:
            head = f.read(2)
    else:
        pos = path.tell()
        head = path.read(2)
        path.seek(pos)
    return head[:1] == b"\x80"

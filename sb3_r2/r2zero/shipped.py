"""The models shipped in ``sb3_r2/models/`` and the choice of the one nearest to an instance set.

Every ``{prefix}*.zip`` of a kind (:data:`MODEL_KINDS`: ``binpack`` for R2Zero, ``supervised`` for the supervised
baseline) is a candidate, so a new model file (``binpack3d_20_s30.zip``) is a drop-in. What each was trained on is
read from the zip's JSON ``data`` alone (no torch, nothing unpickled): its ``trained_on`` (:mod:`model_info`), else
its entry in ``sb3_r2/models/index.json`` (the models shipped before the metadata existed: side 10, 10 items; the
index spares rewriting their binaries, so their SHA-256, which resumable runs record, stays), else what its
observation space tells (side unknown). :func:`nearest_model` picks by dimension (it must match), then the instance
family (:mod:`sb3_r2.envs.generator`: a model of the same family first), then item count, then side.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_r2.common.serialization import FORMAT_KEY, read_model_zip
from sb3_r2.r2zero.model_info import check_trained_on, describe, generator_of, trained_on_from_space

__all__ = ["MODEL_KINDS", "ShippedModel", "model_trained_on", "models_folder", "nearest_model", "shipped_models"]

#: kind of shipped model -> (file name prefix, how it is described, the script that trains it)
MODEL_KINDS: dict[str, tuple[str, str, str]] = {
    "r2": ("binpack", "R2Zero", "examples/train_default_models.py"),
    "supervised": ("supervised", "supervised", "examples/train_supervised.py"),
}
#: the item count and side a choice assumes when the caller gives none (the paper's default cell, and the
#: 10-item models shipped first)
DEFAULT_N_ITEMS = 10


@dataclass(frozen=True)
class ShippedModel:
    """A model file and what it was trained on (``{"problem", "dim", "n_items", "side"}``, ``None`` where unknown)."""

    path: Path
    trained_on: dict[str, Any]

    def describe(self) -> str:
        """``"binpack3d_10.zip (3D, 10 items, side 10)"``."""
        return f"{self.path.name} ({describe(self.trained_on)})"


def models_folder() -> Path:
    """``sb3_r2/models/`` of the installed package."""
    return Path(str(importlib.resources.files("sb3_r2") / "models"))


def _index(folder: Path) -> dict[str, Any]:
    path = folder / "index.json"
    if not path.is_file():
        return {}
    try:
        models = json.loads(path.read_text()).get("models", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return models if isinstance(models, dict) else {}


@functools.lru_cache(maxsize=64)
def _read_trained_on(path: str, mtime_ns: int) -> dict[str, Any] | None:
    # the mtime is part of the key: a model re-saved in place is read again
    try:
        _, raw = read_model_zip(path)
    except (ValueError, OSError):
        return None
    if "trained_on" in raw:
        try:
            return check_trained_on(raw["trained_on"], path)
        except ValueError:
            return None
    desc = raw.get(FORMAT_KEY)
    return trained_on_from_space(desc.get("observation_space") if isinstance(desc, dict) else None)


def model_trained_on(path: str | Path, index: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """What the model file ``path`` was trained on; ``None`` when it is not a readable model.

    Its own ``trained_on`` wins; a file without one takes the known values of its ``index`` entry (default: the
    ``index.json`` of its folder) over what its observation space tells.
    """
    path = Path(path)
    try:
        found = _read_trained_on(str(path), path.stat().st_mtime_ns)
    except OSError:
        return None
    if found is None:
        return None
    entry = (_index(path.parent) if index is None else index).get(path.name)
    if isinstance(entry, dict) and isinstance(entry.get("trained_on"), dict):
        try:
            listed = check_trained_on(entry["trained_on"], str(path.parent / "index.json"))
        except ValueError:
            listed = {}
        # a file's own metadata is the truth; the index only fills what the old files cannot tell
        found = {**found, **{k: v for k, v in listed.items() if v is not None and found.get(k) is None}}
    return found


def shipped_models(kind: str = "r2", folder: str | Path | None = None) -> list[ShippedModel]:
    """Every readable ``{prefix}*.zip`` of ``kind`` in ``folder`` (default :func:`models_folder`), by name.

    :raises ValueError: an unknown ``kind``.
    """
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; choose from {', '.join(MODEL_KINDS)}")
    folder = models_folder() if folder is None else Path(folder)
    prefix = MODEL_KINDS[kind][0]
    index = _index(folder)
    out = []
    for path in sorted(folder.glob(f"{prefix}*.zip")) if folder.is_dir() else []:
        trained_on = model_trained_on(path, index)
        if trained_on is not None and path.is_file():
            out.append(ShippedModel(path, trained_on))
    return out


def nearest_model(
    dim: int,
    kind: str = "r2",
    *,
    n_items: int | None = None,
    side: int | None = None,
    folder: str | Path | None = None,
    generator: str | None = None,
) -> ShippedModel:
    """The shipped model of ``kind`` nearest to ``dim``-D instances of ``n_items`` items cut from side ``side``.

    The dimension must match; then a model trained on the instances' family ``generator`` comes first (then one
    trained on ``mixed``, which holds both families, then the others); then the least ``|items - n_items|`` wins (a
    tie: the larger model), then the least ``|side - side|`` (a model whose side is unknown comes after those whose
    side is known), then the file name. ``n_items=None`` means :data:`DEFAULT_N_ITEMS`; ``side=None`` does not
    compare sides; ``generator=None`` does not compare families (a model without one was trained on ``cut``).

    :raises FileNotFoundError: no shipped model of ``kind`` for ``dim``-D instances (the line lists those shipped).
    """
    models = shipped_models(kind, folder)  # an unknown kind raises here
    _, what, script = MODEL_KINDS[kind]
    fits = [m for m in models if m.trained_on.get("dim") == dim]
    if not fits:
        have = "; ".join(m.describe() for m in models) or "none"
        where = models_folder() if folder is None else Path(folder)
        raise FileNotFoundError(
            f"no shipped {what} model fits {dim}D instances (shipped in {where}: {have}); "
            f"pass --model PATH or train one with {script}"
        )
    n = DEFAULT_N_ITEMS if n_items is None else int(n_items)

    def key(m: ShippedModel) -> tuple:
        mn, ms = m.trained_on.get("n_items"), m.trained_on.get("side")
        items_gap = abs(mn - n) if mn is not None else float("inf")
        side_gap = 0 if side is None else (abs(ms - side) if ms is not None else float("inf"))
        family = generator_of(m.trained_on)
        family_gap = 0 if generator is None or family == generator else (1 if family == "mixed" else 2)
        return (family_gap, items_gap, -(mn or 0), side_gap, m.path.name)

    return min(fits, key=key)

"""Using a trained network: the shipped model files, cached loading, and greedy play of the policy.

:func:`default_model_path` picks, among the models shipped in ``sb3_r2/models/`` (``binpack*.zip`` trained by
R2Zero, ``supervised*.zip`` by the supervised baseline of appendix B), the one nearest to the instances
(:func:`sb3_r2.r2zero.shipped.nearest_model`: dimension, then items, then side); :func:`load_model` reads a model
once per process and file version; :func:`greedy_packing` and :func:`greedy_tour` (the problem adapters',
:mod:`sb3_r2.problems`) play the network's masked argmax at every move (appendix C's "network without MCTS").
"""

from __future__ import annotations

import functools
import importlib.resources
from pathlib import Path

from sb3_r2.common.files import check_input_file
from sb3_r2.problems import space_problem
from sb3_r2.problems.binpack import check_dim, greedy_packing
from sb3_r2.problems.tsp import greedy_tour
from sb3_r2.r2zero.r2zero import R2Zero
from sb3_r2.r2zero.shipped import MODEL_KINDS, nearest_model

__all__ = ["MODEL_KINDS", "default_model_path", "default_tsp_model_path", "greedy_packing", "greedy_tour", "load_model"]


def default_model_path(dim: int, kind: str = "r2", *, n_items: int | None = None, side: int | None = None) -> Path:
    """Path of the shipped model of ``kind`` (:data:`MODEL_KINDS`) nearest to ``dim``-D instances of ``n_items``
    items cut from side ``side`` (:func:`~sb3_r2.r2zero.shipped.nearest_model`; ``None``: 10 items, any side).

    :param dim: 2 or 3.
    :param kind: ``"r2"`` (R2Zero, for ``r2``, ``r2-net``, ``r2-cpsat``) or ``"supervised"``.
    :param n_items: items per instance.
    :param side: side of the square/cube the instances were cut from.
    :raises FileNotFoundError: when no shipped model fits ``dim``.
    :raises ValueError: an unknown ``kind``.
    """
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; choose from {', '.join(MODEL_KINDS)}")
    return nearest_model(dim, kind, n_items=n_items, side=side).path


def default_tsp_model_path(n_cities: int) -> Path:
    """The shipped TSP model ``sb3_r2/models/tsp_{n}.zip`` trained on the city count nearest ``n_cities`` (ties: the
    larger; the set network reads any number of cities).

    :raises FileNotFoundError: when none is installed.
    """
    folder = Path(str(importlib.resources.files("sb3_r2") / "models"))
    sizes = sorted(int(p.stem.split("_")[1]) for p in folder.glob("tsp_*.zip") if p.stem.split("_")[1].isdigit())
    if not sizes:
        raise FileNotFoundError(f"no TSP model in {folder}; pass --model PATH or train one: sb3-r2 train --env TSP-v0")
    n = min(sizes, key=lambda s: (abs(s - n_cities), -s))
    return folder / f"tsp_{n}.zip"


@functools.lru_cache(maxsize=4)
def _load(path: str, mtime_ns: int, trust_pickle: bool) -> R2Zero:
    # the mtime is part of the key: a model re-saved in place is re-read
    return R2Zero.load(path, device="cpu", trust_pickle=trust_pickle)


def load_model(
    model: str | None,
    dim: int | None = None,
    *,
    n_items: int | None = None,
    side: int | None = None,
    kind: str = "r2",
    problem: str = "binpack",
    n_cities: int = 20,
    trust_pickle: bool = False,
) -> R2Zero:
    """The R2Zero model at ``model``, cached per process and file version; by default the shipped one nearest to
    ``dim``-D instances of ``n_items`` items of side ``side`` (:func:`default_model_path`, of ``kind``; bin packing)
    or for ``n_cities`` (:func:`default_tsp_model_path`, ``problem="tsp"``).

    Nothing in the file is unpickled (:meth:`R2Zero.load <sb3_r2.r2zero.R2Zero.load>`) unless ``trust_pickle``.

    :param dim: the bin-packing dimension (``problem="binpack"``).
    :param problem: ``"binpack"`` or ``"tsp"``; a model of another problem is refused.
    :param n_cities: the instance size a default TSP model is chosen for.
    :raises FileNotFoundError: missing file.
    :raises ValueError: a folder or another file that is not a regular file, not a saved model, a file that needs
        unpickling, a model for another problem, or for another dimension.
    """
    if model is not None:
        path = Path(model)
    elif problem == "tsp":
        path = default_tsp_model_path(n_cities)
    else:
        path = default_model_path(dim, kind, n_items=n_items, side=side)
    check_input_file(path, "model")
    m = _load(str(path.resolve()), path.stat().st_mtime_ns, bool(trust_pickle))
    trained = space_problem(m.observation_space)["problem"]
    if trained is not None and trained != problem:
        raise ValueError(f"model {path} was trained on {trained}, not {problem}")
    if problem == "binpack":
        check_dim(m.observation_space, dim, f"model {path}")
    return m

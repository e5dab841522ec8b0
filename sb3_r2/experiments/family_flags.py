"""The instance-family flags of ``sb3-r2 train`` and ``sb3-r2 benchmark``: ``--generator cut|uniform|mixed``,
``--edge-min``, ``--edge-max`` (:mod:`sb3_r2.envs.generator`), checked into a family header in one line.

``cut`` (appendix A, from ``--side``) stays the default. ``uniform`` draws every item edge uniformly in
``[--edge-min, --edge-max]`` and ignores ``--side``; ``mixed`` draws half its instances from each and needs all
three. The header is what an instances file and a model's ``trained_on`` record.
"""

from __future__ import annotations

import argparse
from typing import Any

from sb3_r2.envs.generator import GENERATORS, check_generator
from sb3_r2.envs.instances import MAX_ITEM_SIDE
from sb3_r2.experiments.argtypes import positive_int

__all__ = ["add_family_arguments", "check_family_training", "family_from_args", "family_from_record", "family_record"]


def add_family_arguments(group: Any) -> None:
    """Add ``--generator``, ``--edge-min`` and ``--edge-max`` to an argparse parser or group."""
    group.add_argument(
        "--generator",
        choices=GENERATORS,
        default="cut",
        help="instances: cut (appendix A: a square/cube of --side cut into items; the default), uniform (every edge "
        "uniform in [--edge-min, --edge-max]; --side is ignored), mixed (half of each)",
    )
    group.add_argument("--edge-min", type=positive_int, default=None, help="--generator uniform/mixed: least item edge")
    group.add_argument("--edge-max", type=positive_int, default=None, help="--generator uniform/mixed: largest item edge")


def family_from_args(args: argparse.Namespace, dim: int, n_items: int, side: int) -> dict[str, Any]:
    """The family header of the flags (:func:`~sb3_r2.envs.generator.generator_header`).

    :raises ValueError: edges given to ``cut``, missing or crossed edges, an edge past the instance files' largest
        side, or an item count the family cannot draw; one line naming the flags.
    """
    if args.generator == "cut":
        if args.edge_min is not None or args.edge_max is not None:
            raise ValueError("--edge-min and --edge-max apply to --generator uniform or mixed, not cut (which uses --side)")
    else:
        if args.edge_min is None or args.edge_max is None:
            raise ValueError(f"--generator {args.generator} needs --edge-min and --edge-max (e.g. 2 and 15)")
        if args.edge_min > args.edge_max:
            raise ValueError(f"--edge-min must be at most --edge-max, got {args.edge_min} > {args.edge_max}")
        if args.edge_max > MAX_ITEM_SIDE:
            raise ValueError(f"--edge-max must be at most {MAX_ITEM_SIDE} (the largest item side), got {args.edge_max}")
    try:
        return check_generator(args.generator, dim, n_items, side, args.edge_min, args.edge_max)
    except ValueError as e:
        raise ValueError(f"--generator {args.generator}: {e}") from None


def family_record(header: dict[str, Any]) -> dict[str, Any]:
    """What a training checkpoint's record keeps of the family (``{}`` for ``cut``, the record of earlier versions)."""
    if header["name"] == "cut":
        return {}
    return {"generator": header["name"], "edge_min": header.get("edge_min"), "edge_max": header.get("edge_max")}


def family_from_record(record: dict[str, Any], args: argparse.Namespace, path: Any) -> None:
    """Take a resumed checkpoint's family into ``args`` (the checkpoint wins, as its env does); a record without one
    was a ``cut`` run.

    :raises ValueError: a family that is not one of :data:`~sb3_r2.envs.generator.GENERATORS`, or edges that are not
        positive integers; one line naming ``path``.
    """
    name = record.get("generator", "cut")
    if name not in GENERATORS:
        raise ValueError(f"{path}: its generator {str(name)[:40]!r} is not one of {', '.join(GENERATORS)}")
    edges = [record.get("edge_min"), record.get("edge_max")]
    for key, v in zip(("edge_min", "edge_max"), edges):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ValueError(f"{path}: its {key} {str(v)[:40]!r} is not a positive integer")
    args.generator, args.edge_min, args.edge_max = name, *edges


def check_family_training(generator: dict | None, train_budget: float, model: str | None, uses_model: bool) -> None:
    """Refuse per-size training on a family other than ``cut`` (it would train cut models for those cells).

    :param uses_model: whether the benchmark's methods play an R2Zero model.

    :raises ValueError: one line naming the flags that avoid it.
    """
    if generator is None or generator["name"] == "cut" or train_budget <= 0 or model is not None:
        return
    if uses_model:
        raise ValueError(
            f"--generator {generator['name']}: per-size training makes cut models; pass --train-budget 0 (the nearest "
            "shipped model, of the instances' family first) or --model"
        )

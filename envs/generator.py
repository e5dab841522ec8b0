"""Instance generator of the R2 paper (appendix A, Algorithm "BPP Generator").

A square (2D) or cube (3D) of integer side is split into ``n_items`` integer boxes. Interpretations we
made where the paper is silent:

- *Pop an item randomly by volume*: among boxes that can still be split (an edge of length ≥ 2), one is
  drawn with probability proportional to its area/volume.
- *Choose an axis randomly by the length of edge*: among that box's axes of length ≥ 2, with probability
  proportional to the edge length.
- *Choose a position by the distance to the centre of the edge*: a cut at integer offset ``p`` in
  ``1..e-1`` is drawn with weight ``min(p, e - p)``, i.e. triangular, largest at the middle.
- The returned items are shuffled, and each item's dimensions are listed in a random order, so that
  neither the item order nor the listed orientation leaks the optimal packing.

The optimal packing (the pieces where they were cut) has reward exactly 1 because the bin is the
square/cube itself.

A second family, ``uniform`` (:func:`generate_uniform`), draws every item edge independently and uniformly from
``[edge_min, edge_max]``: instances whose best packing is unknown and need not be a square/cube, the wider range of
problems the paper's sec. 6 asks for (its cut instances "do not contain any spare space"). There ``C*`` (the ideal
square/cube around the items' total volume) is only a lower bound, so ``C*/C`` is a bound ratio. ``mixed`` draws
half its instances from each family (:func:`generate_set`, :func:`draw_instance`).
"""

from __future__ import annotations

import numpy as np

from sb3_r2.envs.instances import MAX_ITEM_SIDE

__all__ = [
    "GENERATORS",
    "MAX_UNIFORM_ITEMS",
    "check_generator",
    "draw_instance",
    "generate",
    "generate_set",
    "generate_uniform",
    "generator_header",
]

#: instance families: ``cut`` (appendix A, the default), ``uniform`` (independent uniform edges), ``mixed`` (half each)
GENERATORS = ("cut", "uniform", "mixed")
#: most items of a ``uniform`` instance (``cut`` is bounded by ``side**dim`` instead); far beyond the benchmarks
#: (50 items), it keeps a mistyped count from filling the memory
MAX_UNIFORM_ITEMS = 100_000


def generate(
    dim: int,
    n_items: int,
    side: int = 10,
    seed: int | np.random.Generator | None = None,
    *,
    return_solution: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split a square/cube of side ``side`` into ``n_items`` integer boxes (appendix A).

    :param dim: 2 or 3.
    :param n_items: number of items, ``1 <= n_items <= side**dim``.
    :param side: integer side of the square/cube (the paper uses 10).
    :param seed: seed or generator; the same seed gives the same instance.
    :param return_solution: also return the optimal packing.
    :return: items, shape ``(N, dim)`` int64; with ``return_solution`` also ``(positions, sizes)`` of the
        optimal packing, each shape ``(N, dim)``, where ``sizes[i]`` is a rotation of ``items[i]``.
    """
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    if int(side) != side or side < 1:
        raise ValueError(f"side must be a positive integer, got {side!r}")
    if int(n_items) != n_items or not 1 <= n_items <= side**dim:
        raise ValueError(f"n_items must be an integer in [1, side**dim = {side**dim}], got {n_items!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    lo = [np.zeros(dim, dtype=np.int64)]
    sz = [np.full(dim, side, dtype=np.int64)]
    # each box's split weight, kept beside the boxes (recomputing it for every box at every split was quadratic in
    # Python); the same values in the same order as that, so a seed gives the same instance as before
    weights = [_split_weight(sz[0])]
    while len(sz) < n_items:
        vol = np.array(weights)
        k = int(rng.choice(len(sz), p=vol / vol.sum()))
        box_lo, box = lo.pop(k), sz.pop(k)
        weights.pop(k)
        edge = np.where(box >= 2, box, 0).astype(np.float64)
        axis = int(rng.choice(dim, p=edge / edge.sum()))
        e = int(box[axis])
        cuts = np.arange(1, e)
        w = np.minimum(cuts, e - cuts).astype(np.float64)
        cut = int(rng.choice(cuts, p=w / w.sum()))
        a, b = box.copy(), box.copy()
        a[axis] = cut
        b[axis] = e - cut
        b_lo = box_lo.copy()
        b_lo[axis] += cut
        lo += [box_lo, b_lo]
        sz += [a, b]
        weights += [_split_weight(a), _split_weight(b)]
    order = rng.permutation(n_items)
    positions = np.stack(lo)[order]
    sizes = np.stack(sz)[order]
    items = np.stack([s[rng.permutation(dim)] for s in sizes])
    if return_solution:
        return items, positions, sizes
    return items


def _check_edges(edge_min: object, edge_max: object) -> tuple[int, int]:
    for name, v in (("edge_min", edge_min), ("edge_max", edge_max)):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{name} must be an integer, got {v!r}")
    if edge_min < 1:
        raise ValueError(f"edge_min must be at least 1, got {edge_min}")
    if edge_min > edge_max:
        raise ValueError(f"edge_min must be at most edge_max, got edge_min={edge_min} > edge_max={edge_max}")
    if edge_max > MAX_ITEM_SIDE:
        raise ValueError(f"edge_max must be at most {MAX_ITEM_SIDE} (the largest item side), got {edge_max}")
    return int(edge_min), int(edge_max)


def generate_uniform(
    dim: int,
    n_items: int,
    edge_min: int,
    edge_max: int,
    seed: int | np.random.Generator | None = None,
) -> np.ndarray:
    """Items whose ``dim`` edges are drawn independently and uniformly from the integers ``edge_min..edge_max``.

    :param dim: 2 or 3.
    :param n_items: number of items, ``1 <= n_items <=`` :data:`MAX_UNIFORM_ITEMS`.
    :param edge_min: least edge, at least 1.
    :param edge_max: largest edge, ``edge_min <= edge_max <=`` :data:`~sb3_r2.envs.instances.MAX_ITEM_SIDE`.
    :param seed: seed or generator; the same seed gives the same instance.
    :return: items, shape ``(N, dim)`` int64.
    :raises ValueError: a bad argument, in one line.
    """
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    if isinstance(n_items, bool) or int(n_items) != n_items or not 1 <= n_items <= MAX_UNIFORM_ITEMS:
        raise ValueError(f"n_items must be an integer in [1, {MAX_UNIFORM_ITEMS}], got {n_items!r}")
    lo, hi = _check_edges(edge_min, edge_max)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return rng.integers(lo, hi, size=(int(n_items), dim), endpoint=True, dtype=np.int64)


def check_generator(
    generator: str, dim: int, n_items: int, side: int = 10, edge_min: int | None = None, edge_max: int | None = None
) -> dict:
    """Check a family's arguments and return its header (:func:`generator_header`).

    ``cut`` needs ``n_items <= side**dim``; ``uniform`` needs ``edge_min`` and ``edge_max``; ``mixed`` needs both.

    :raises ValueError: a bad argument, in one line naming it.
    """
    if generator not in GENERATORS:
        raise ValueError(f"generator must be one of {', '.join(GENERATORS)}, got {generator!r}")
    if generator in ("cut", "mixed"):
        if isinstance(side, bool) or int(side) != side or side < 1:
            raise ValueError(f"side must be a positive integer, got {side!r}")
        if not 1 <= n_items <= side**dim:
            raise ValueError(f"n_items must be in [1, side**dim = {side**dim}] for cut instances, got {n_items}")
    if generator in ("uniform", "mixed"):
        if edge_min is None or edge_max is None:
            raise ValueError(f"the {generator} generator needs edge_min and edge_max (e.g. 2 and 15)")
        _check_edges(edge_min, edge_max)
        if not 1 <= n_items <= MAX_UNIFORM_ITEMS:
            raise ValueError(f"n_items must be in [1, {MAX_UNIFORM_ITEMS}], got {n_items}")
    elif edge_min is not None or edge_max is not None:
        raise ValueError("edge_min and edge_max apply to the uniform and mixed generators, not cut (which uses side)")
    return generator_header(generator, side, edge_min, edge_max)


def generator_header(generator: str, side: int = 10, edge_min: int | None = None, edge_max: int | None = None) -> dict:
    """What an instances file and a model's ``trained_on`` record of a family: ``{"name": "cut", "side": 10}``,
    ``{"name": "uniform", "edge_min": 2, "edge_max": 15}``, or for ``mixed`` all three."""
    out: dict = {"name": generator}
    if generator in ("cut", "mixed"):
        out["side"] = int(side)
    if generator in ("uniform", "mixed"):
        out["edge_min"], out["edge_max"] = int(edge_min), int(edge_max)
    return out


def draw_instance(
    header: dict, dim: int, n_items: int, rng: np.random.Generator, *, uniform: bool | None = None
) -> np.ndarray:
    """One instance of the family ``header`` describes (:func:`generator_header`).

    :param uniform: for ``mixed``, which half this instance belongs to; ``None`` draws it from ``rng`` with
        probability 1/2 (as the env does at every reset).
    """
    name = header["name"]
    if name == "mixed" and uniform is None:
        uniform = bool(rng.random() < 0.5)
    if name == "uniform" or (name == "mixed" and uniform):
        return generate_uniform(dim, n_items, header["edge_min"], header["edge_max"], rng)
    return generate(dim, n_items, header["side"], rng)


def generate_set(header: dict, dim: int, n_items: int, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``count`` instances of the family ``header`` describes; ``mixed`` alternates cut (even positions) and
    uniform (odd positions), so that a set holds half of each."""
    return [draw_instance(header, dim, n_items, rng, uniform=k % 2 == 1) for k in range(count)]
def _split_weight(box: np.ndarray) -> float:
    """A box's chance to be split next, up to normalisation: its area/volume, 0 when no edge can be cut."""
    return float(np.prod(box)) if box.max() >= 2 else 0.0

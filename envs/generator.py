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
"""

from __future__ import annotations

import numpy as np

__all__ = ["generate"]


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


def _split_weight(box: np.ndarray) -> float:
    """A box's chance to be split next, up to normalisation: its area/volume, 0 when no edge can be cut."""
    return float(np.prod(box)) if box.max() >= 2 else 0.0

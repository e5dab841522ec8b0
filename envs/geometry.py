"""Geometry of the single-bin packing problem of the R2 paper (sec. 3.1).

Everything here works in *internal 3D coordinates* ``(x, y, z)`` with gravity along ``z``. A 2D
instance ``(w, h)`` is embedded as ``(w, 1, h)``: the dummy middle axis has length 1 for every item, so
a single compiled kernel serves both dimensions. :func:`to_internal` / :func:`from_internal` convert.

Array shapes follow the mctx convention and are documented on every function: ``N`` items, ``P`` placed
items, ``R`` orientation rows, ``M`` candidates.

Candidate rule (documented in the README, "Candidate placements"):

1. horizontal coordinates ``x`` from ``{0} ∪ {x_j + sx_j}`` and ``y`` from ``{0} ∪ {y_j + sy_j}`` over
   placed items ``j`` (all combinations);
2. the item is dropped from above: ``z`` is the highest top among placed items whose footprint
   overlaps the item's footprint (open intervals), or 0;
3. with ``support=True``, when ``z > 0`` the item's centre of gravity (footprint centre) must lie in the
   closed footprint of a placed item whose top is exactly ``z``;
4. the placement is kept only if it is *tight* along each horizontal axis: at 0, or touching the far
   face of a placed item that overlaps it (open intervals) along the two other axes;
5. only one representative (lowest index) of each group of unplaced items with equal sorted dimensions
   generates candidates, and equal orientations of one item are deduplicated.

If rule 4 leaves nothing (rare), rule 4 is dropped for that state, so an episode never dead-ends:
``x = max extent, y = 0`` lies beyond every placed item and is always floor-supported.
"""

from __future__ import annotations

import itertools

import numba as nb
import numpy as np

from sb3_r2.envs.costs import (  # noqa: F401 (re-exported: the costs' old home)
    bin_cost,
    ideal_cost,
    item_volumes,
    packing_cost,
    packing_reward,
    packing_utilisation,
    total_volume,
)
from sb3_r2.envs.instances import MAX_ITEM_SIDE  # one bound for instance files, the env and the solvers
from sb3_r2.envs.verify import MAX_LISTED_OVERLAPS, check_packing  # noqa: F401 (re-exported: the check's old home)

__all__ = [
    "MAX_ITEM_SIDE",
    "bin_cost",
    "candidate_placements",
    "check_item_sides",
    "check_packing",
    "ideal_cost",
    "item_volumes",
    "observation_features",
    "orientations",
    "packing_cost",
    "packing_reward",
    "packing_utilisation",
    "total_volume",
]


def orientations(dims: np.ndarray) -> np.ndarray:
    """Distinct axis-aligned rotations of one item.

    :param dims: item dimensions, shape ``(dim,)`` with ``dim`` 2 or 3.
    :return: distinct permutations, shape ``(R, dim)``, in lexicographic order of the permutation
        index (so the identity comes first); 2 at most in 2D, 6 at most in 3D.
    """
    dims = np.asarray(dims, dtype=np.int64)
    seen: list[tuple[int, ...]] = []
    for perm in itertools.permutations(range(len(dims))):
        t = tuple(int(dims[p]) for p in perm)
        if t not in seen:
            seen.append(t)
    return np.array(seen, dtype=np.int64)


def to_internal(a: np.ndarray, dim: int, fill: int) -> np.ndarray:
    """Embed ``(..., dim)`` coordinates into internal 3D coordinates ``(..., 3)``.

    :param fill: value of the dummy middle axis in 2D (1 for sizes, 0 for positions).
    """
    a = np.asarray(a, dtype=np.int64)
    if dim == 3:
        return a
    out = np.full(a.shape[:-1] + (3,), fill, dtype=np.int64)
    out[..., 0] = a[..., 0]
    out[..., 2] = a[..., 1]
    return out


def from_internal(a: np.ndarray, dim: int) -> np.ndarray:
    """Inverse of :func:`to_internal`: ``(..., 3)`` to ``(..., dim)``."""
    return a if dim == 3 else a[..., [0, 2]]


def check_item_sides(items: np.ndarray, where: str = "items") -> None:
    """Raise ``ValueError`` naming ``where`` if some item side exceeds :data:`MAX_ITEM_SIDE`.

    :param items: item dimensions, shape ``(N, dim)``.
    """
    items = np.asarray(items)
    if items.size and int(items.max()) > MAX_ITEM_SIDE:
        k = int(np.argmax(items.max(axis=1)))
        raise ValueError(
            f"{where}: item {k} has a side of {int(items[k].max())}, above the largest supported side {MAX_ITEM_SIDE}"
        )


@nb.njit(cache=True, nogil=True)
def _candidates_kernel(pos, size, placed, o_size, o_item, cls, support, strict, flat):  # pragma: no cover - compiled
    n = pos.shape[0]
    # Every index below is checked here once, so that no input, however inconsistent, makes the kernel
    # read or write outside its arrays (numba does not bounds-check); the loops cost O(N + R).
    if pos.shape[1] != 3 or size.shape[0] != n or size.shape[1] != 3 or placed.shape[0] != n or cls.shape[0] != n:
        raise ValueError("candidate kernel: pos, size (N, 3), placed and cls (N,) disagree in shape")
    if o_size.shape[1] != 3 or o_item.shape[0] != o_size.shape[0]:
        raise ValueError("candidate kernel: o_size must be (R, 3) and o_item (R,)")
    for i in range(n):
        if cls[i] < 0 or cls[i] >= n:
            raise ValueError("candidate kernel: a shape class is outside [0, N)")
        if placed[i]:
            for a in range(3):
                if pos[i, a] < 0 or size[i, a] <= 0:
                    raise ValueError("candidate kernel: a placed item has a negative position or a non-positive size")
    for r in range(o_size.shape[0]):
        if o_item[r] < 0 or o_item[r] >= n:
            raise ValueError("candidate kernel: an orientation row names an item outside [0, N)")
        for a in range(3):
            if o_size[r, a] <= 0:
                raise ValueError("candidate kernel: an orientation has a non-positive size")
    rep = np.zeros(n, np.bool_)
    seen = np.zeros(n, np.bool_)
    for i in range(n):
        if not placed[i] and not seen[cls[i]]:
            rep[i] = True
            seen[cls[i]] = True
    idx = np.empty(n, np.int64)
    p = 0
    for j in range(n):
        if placed[j]:
            idx[p] = j
            p += 1
    plo = np.empty((p, 3), np.int64)
    phi = np.empty((p, 3), np.int64)
    for k in range(p):
        for a in range(3):
            plo[k, a] = pos[idx[k], a]
            phi[k, a] = pos[idx[k], a] + size[idx[k], a]
    xs = np.empty(p + 1, np.int64)
    ys = np.empty(p + 1, np.int64)
    xs[0] = 0
    ys[0] = 0
    for k in range(p):
        xs[k + 1] = phi[k, 0]
        ys[k + 1] = phi[k, 1]
    xs = np.unique(xs)
    # flat: a 2D instance, whose dummy middle axis must stay at 0
    ys = np.zeros(1, np.int64) if flat else np.unique(ys)
    n_rows = o_size.shape[0]
    cap = n_rows * xs.shape[0] * ys.shape[0]
    out_row = np.empty(cap, np.int64)
    out_pos = np.empty((cap, 3), np.int64)
    # per (row, x): the placed items overlapping the footprint along x (``lx``) and those whose far x face is
    # at x (``tx``). Every item the checks below can hit is in one of them: the drop height and the y
    # tightness need the x overlap, and so does support (the footprint centre lies strictly inside it).
    # ``tx`` depends on x only and ``lx`` on (x, the row's x extent a), so both are listed once and shared by
    # every row with that extent (many rows share one: items are cut from a small integer cube)
    nx = xs.shape[0]
    t_cnt = np.zeros(nx, np.int64)
    t_idx = np.empty((nx, p), np.int64)
    for xi in range(nx):
        for k in range(p):
            if phi[k, 0] == xs[xi]:
                t_idx[xi, t_cnt[xi]] = k
                t_cnt[xi] += 1
    # the lists are kept per distinct x extent (index ``ai``), never per extent value, so that memory does not
    # grow with the coordinates
    amax = 0
    for r in range(n_rows):
        amax = max(amax, o_size[r, 0])
    # small sides (the usual case): indexed by the extent itself, O(R) memory; else by its rank
    direct = amax <= 4 * n_rows
    if direct:
        n_a = amax + 1
        a_idx = o_item  # unused: only typed like the rank table, no allocation on the hot path
    else:
        a_vals = np.unique(o_size[:, 0])
        a_idx = np.searchsorted(a_vals, o_size[:, 0])
        n_a = a_vals.shape[0]
    l_cnt = np.full((n_a, nx), -1, np.int64)
    l_idx = np.empty((n_a, nx, p), np.int64)
    # yface[yi]: some item of ``lx`` ends at ys[yi], which y tightness needs (off y = 0): other y are skipped
    # unchecked. ``ys`` holds every far y face when it has more than one value (then the instance is not flat)
    ny = ys.shape[0]
    skip_y = strict and ny > 1
    yface = np.zeros(ny, np.bool_)
    y_at = np.searchsorted(ys, phi[:, 1]) if skip_y else idx  # unused when not skip_y
    m = 0
    for r in range(n_rows):
        it = o_item[r]
        if placed[it] or not rep[it]:
            continue
        a = o_size[r, 0]
        ai = a if direct else a_idx[r]
        b = o_size[r, 1]
        c = o_size[r, 2]
        for xi in range(nx):
            x = xs[xi]
            if l_cnt[ai, xi] < 0:
                q = 0
                for k in range(p):
                    if x < phi[k, 0] and plo[k, 0] < x + a:
                        l_idx[ai, xi, q] = k
                        q += 1
                l_cnt[ai, xi] = q
            q = l_cnt[ai, xi]
            lx = l_idx[ai, xi]
            nt = t_cnt[xi]
            txl = t_idx[xi]
            if skip_y:
                for u in range(q):
                    yface[y_at[lx[u]]] = True
            yi = -1
            for y in ys:
                yi += 1
                if skip_y and y != 0 and not yface[yi]:
                    continue
                z = 0
                for u in range(q):
                    k = lx[u]
                    if y < phi[k, 1] and plo[k, 1] < y + b and phi[k, 2] > z:
                        z = phi[k, 2]
                if support and z > 0:
                    cx2 = 2 * x + a
                    cy2 = 2 * y + b
                    ok = False
                    for u in range(q):
                        k = lx[u]
                        if (
                            phi[k, 2] == z
                            and 2 * plo[k, 0] <= cx2
                            and cx2 <= 2 * phi[k, 0]
                            and 2 * plo[k, 1] <= cy2
                            and cy2 <= 2 * phi[k, 1]
                        ):
                            ok = True
                            break
                    if not ok:
                        continue
                if strict:
                    tx = x == 0
                    if not tx:
                        for u in range(nt):
                            k = txl[u]
                            if y < phi[k, 1] and plo[k, 1] < y + b and z < phi[k, 2] and plo[k, 2] < z + c:
                                tx = True
                                break
                    if not tx:
                        continue
                    ty = y == 0
                    if not ty:
                        for u in range(q):
                            k = lx[u]
                            if phi[k, 1] == y and z < phi[k, 2] and plo[k, 2] < z + c:
                                ty = True
                                break
                    if not ty:
                        continue
                out_row[m] = r
                out_pos[m, 0] = x
                out_pos[m, 1] = y
                out_pos[m, 2] = z
                m += 1
            if skip_y:
                for u in range(q):
                    yface[y_at[lx[u]]] = False
    return out_row[:m], out_pos[:m]


@nb.njit(cache=True, nogil=True)
def _features_kernel(
    dims_sorted,
    placed,
    pos,
    size,
    cand_row,
    cand_pos,
    cand_ext,
    o_size,
    o_item,
    volumes,
    placed_volume,
    t,
    total_volume,
    scale,
    dim,
    n_slots,
    k_slots,
):  # pragma: no cover - compiled
    n = dims_sorted.shape[0]
    d = dim
    m = cand_row.shape[0]
    # Every index below is checked here once, so that no input, however inconsistent, makes the kernel
    # read or write outside its arrays (numba does not bounds-check); the loop costs O(M).
    if d != 2 and d != 3:
        raise ValueError("features kernel: dim must be 2 or 3")
    if n > n_slots or m > k_slots:
        raise ValueError("features kernel: more items or candidates than observation slots")
    if dims_sorted.shape[1] != d or placed.shape[0] != n or volumes.shape[0] != n:
        raise ValueError("features kernel: dims_sorted (N, dim), placed and volumes (N,) disagree in shape")
    if pos.shape[0] != n or pos.shape[1] != 3 or size.shape[0] != n or size.shape[1] != 3:
        raise ValueError("features kernel: pos and size must be (N, 3)")
    if cand_pos.shape[0] != m or cand_pos.shape[1] != 3 or cand_ext.shape[0] != m or cand_ext.shape[1] != 3:
        raise ValueError("features kernel: cand_pos and cand_ext must be (M, 3)")
    if o_size.shape[1] != 3 or o_item.shape[0] != o_size.shape[0]:
        raise ValueError("features kernel: o_size must be (R, 3) and o_item (R,)")
    for j in range(m):
        r = cand_row[j]
        if r < 0 or r >= o_size.shape[0] or o_item[r] < 0 or o_item[r] >= n:
            raise ValueError("features kernel: a candidate names an orientation row or item out of range")
    inv = 1.0 / scale
    ax = np.array([0, 2, 2]) if d == 2 else np.array([0, 1, 2])
    items = np.zeros((n_slots, 3 * d + 2), np.float32)
    for i in range(n):
        for a in range(d):
            items[i, a] = dims_sorted[i, a] * inv
            items[i, d + 2 + a] = pos[i, ax[a]] * inv
            items[i, 2 * d + 2 + a] = size[i, ax[a]] * inv
        items[i, d] = 1.0
        items[i, d + 1] = 1.0 if placed[i] else 0.0
    actions = np.zeros((k_slots, 3 * d + 4), np.float32)
    c_unit = 2.0 if d == 2 else 3.0
    for j in range(m):
        r = cand_row[j]
        v = volumes[o_item[r]]
        vol_after = placed_volume + v
        cost = 0.0
        prod = 1.0
        for a in range(d):
            e = float(cand_ext[j, ax[a]])
            actions[j, a] = o_size[r, ax[a]] * inv
            actions[j, d + a] = cand_pos[j, ax[a]] * inv
            actions[j, 2 * d + a] = e * inv
            prod *= e
        if d == 2:
            cost = float(cand_ext[j, 0] + cand_ext[j, 2])
        else:
            e0, e1, e2 = float(cand_ext[j, 0]), float(cand_ext[j, 1]), float(cand_ext[j, 2])
            cost = e0 * e1 + e1 * e2 + e0 * e2
        actions[j, 3 * d] = c_unit * vol_after ** ((d - 1) / d) / cost
        actions[j, 3 * d + 1] = vol_after / prod
        actions[j, 3 * d + 2] = (t + 1) / n
        actions[j, 3 * d + 3] = v / total_volume
    return items, actions


def observation_features(
    dims_sorted: np.ndarray,
    placed: np.ndarray,
    pos: np.ndarray,
    size: np.ndarray,
    cand_row: np.ndarray,
    cand_pos: np.ndarray,
    cand_ext: np.ndarray,
    o_size: np.ndarray,
    o_item: np.ndarray,
    volumes: np.ndarray,
    *,
    placed_volume: float,
    t: int,
    total_volume: float,
    scale: float,
    dim: int,
    n_slots: int,
    k_slots: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-item and per-candidate features of a state (the env's observation; see ``BinPackEnv``).

    Lengths are divided by ``scale``. Inputs are in internal 3D coordinates, outputs in ``dim`` axes.

    :param dims_sorted: item dimensions sorted in decreasing order, shape ``(n, dim)``.
    :param cand_row: orientation row per candidate, shape ``(M,)``; ``cand_pos``/``cand_ext`` ``(M, 3)``.
    :return: ``items`` ``(n_slots, 3 dim + 2)`` and ``actions`` ``(k_slots, 3 dim + 4)``, float32, zero-padded.
    """
    return _features_kernel(
        dims_sorted,
        placed,
        pos,
        size,
        cand_row,
        cand_pos,
        cand_ext,
        o_size,
        o_item,
        volumes,
        float(placed_volume),
        int(t),
        float(total_volume),
        float(scale),
        int(dim),
        int(n_slots),
        int(k_slots),
    )


def candidate_placements(
    pos: np.ndarray,
    size: np.ndarray,
    placed: np.ndarray,
    o_size: np.ndarray,
    o_item: np.ndarray,
    cls: np.ndarray,
    *,
    support: bool = True,
    flat: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Feasible candidate placements of a state, in internal 3D coordinates (see the module docstring).

    :param pos: positions of all items, shape ``(N, 3)`` (rows of unplaced items are ignored).
    :param size: rotated sizes of all items, shape ``(N, 3)`` (rows of unplaced items are ignored).
    :param placed: placed flags, shape ``(N,)``.
    :param o_size: orientation table, shape ``(R, 3)``: every distinct rotation of every item.
    :param o_item: item of each orientation row, shape ``(R,)``.
    :param cls: shape class of each item, shape ``(N,)``, values in ``[0, N)``: items with equal sorted
        dimensions share a class, and only the lowest-index unplaced item of a class generates candidates.
    :param support: enforce centre-of-gravity support.
    :param flat: a 2D instance embedded by :func:`to_internal`: the dummy middle axis stays at 0.
    :return: ``(rows, positions)``: orientation row per candidate, shape ``(M,)``, and the dropped
        position, shape ``(M, 3)``, ordered by (row, x, y).
    """
    rows, cpos = _candidates_kernel(pos, size, placed, o_size, o_item, cls, support, True, flat)
    if rows.shape[0] == 0:
        rows, cpos = _candidates_kernel(pos, size, placed, o_size, o_item, cls, support, False, flat)
    return rows, cpos

"""The contact roll-out's kernel (:func:`sb3_r2.baselines.contact_rollout._contact_kernel`) gives exactly the packings
of its first version, kept here as :func:`_contact_kernel_reference`, on reachable leaves: states of random legal
episodes of :class:`~sb3_r2.envs.binpack.BinPackEnv`, 2D and 3D, with and without support, and arbitrary prefixes of
small items with many ties (cubes, squares, equal sides)."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines.contact_rollout import _contact_kernel, contact_complete
from sb3_r2.baselines.ep_rollout import _cost, _permutations, _place
from sb3_r2.baselines.extreme_points import _add_points
from sb3_r2.envs import check_packing
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import from_internal


@nb.njit(cache=True, nogil=True)
def _contact_reference_area(lo, hi, p, box_lo, box_hi, ext):  # pragma: no cover - compiled
    """Area of the faces of the box ``[box_lo, box_hi)`` that touch the floor and walls (coordinate 0), the faces of
    the minimal bin ``ext`` or one of the ``p`` placed items (a length in 2D)."""
    d = box_lo.shape[0]
    total = 0.0
    for a in range(d):
        face = 1.0
        for b in range(d):
            if b != a:
                face *= float(box_hi[b] - box_lo[b])
        if box_lo[a] == 0:
            total += face
        if box_hi[a] == ext[a]:
            total += face
        for j in range(p):
            if hi[j, a] != box_lo[a] and lo[j, a] != box_hi[a]:
                continue
            share = 1.0
            for b in range(d):
                if b != a:
                    o = min(hi[j, b], box_hi[b]) - max(lo[j, b], box_lo[b])
                    if o <= 0:
                        share = 0.0
                        break
                    share *= float(o)
            total += share
    return total


@nb.njit(cache=True, nogil=True)
def _contact_kernel_reference(todo, lo0, hi0, support):  # pragma: no cover - compiled
    """The contact greedy's kernel as first written (commit 3b21210), verbatim but for its names: every move visited in
    point then orientation order and evaluated in full."""
    p0, d = lo0.shape
    g = d - 1
    n_t = todo.shape[0]
    lo = np.empty((p0 + n_t, d), np.int64)
    hi = np.empty((p0 + n_t, d), np.int64)
    ext = np.zeros(d, np.int64)
    for k in range(p0):
        for a in range(d):
            lo[k, a] = lo0[k, a]
            hi[k, a] = hi0[k, a]
            ext[a] = max(ext[a], hi0[k, a])
    eps = np.zeros((1 + (p0 + n_t) * d * (d - 1), d), np.int64)
    new = np.empty((d * (d - 1), d), np.int64)
    n_e = 1
    for k in range(1, p0 + 1):
        n_e = _add_points(lo, hi, k, eps, n_e, new)
    perms = _permutations(d)
    orient = np.empty((perms.shape[0], d), np.int64)
    trial = np.empty(d, np.int64)
    box_lo = np.empty(d, np.int64)
    box_hi = np.empty(d, np.int64)
    new_ext = np.empty(d, np.int64)
    best_pos = np.zeros(d, np.int64)
    out_pos = np.empty((n_t, d), np.int64)
    out_size = np.empty((n_t, d), np.int64)
    p = p0
    for t in range(n_t):
        r_n = 0
        for q in range(perms.shape[0]):
            for a in range(d):
                orient[r_n, a] = todo[t, perms[q, a]]
            dup = False
            for r in range(r_n):
                same = True
                for a in range(d):
                    if orient[r, a] != orient[r_n, a]:
                        same = False
                        break
                if same:
                    dup = True
                    break
            if not dup:
                r_n += 1
        found = False
        best_cost, best_touch, best_r = 0.0, 0.0, 0
        for e in range(n_e):
            for r in range(r_n):
                if found:  # the cost at the floor bounds the move's cost from below
                    for a in range(g):
                        trial[a] = max(ext[a], eps[e, a] + orient[r, a])
                    trial[g] = max(ext[g], orient[r, g])
                    if _cost(trial, d) > best_cost:
                        continue
                z = 0
                for j in range(p):
                    f = True
                    for a in range(g):
                        if not (lo[j, a] < eps[e, a] + orient[r, a] and eps[e, a] < hi[j, a]):
                            f = False
                            break
                    if f and hi[j, g] <= eps[e, g] and hi[j, g] > z:
                        z = hi[j, g]
                for a in range(g):
                    box_lo[a] = eps[e, a]
                box_lo[g] = z
                for a in range(d):
                    box_hi[a] = box_lo[a] + orient[r, a]
                    new_ext[a] = max(ext[a], box_hi[a])
                c = _cost(new_ext, d)
                if found and c > best_cost:
                    continue
                ok = True
                for j in range(p):
                    inter = True
                    for a in range(d):
                        if not (lo[j, a] < box_hi[a] and box_lo[a] < hi[j, a]):
                            inter = False
                            break
                    if inter:
                        ok = False
                        break
                if ok and support and z > 0:
                    ok = False
                    for j in range(p):
                        if hi[j, g] == z:
                            inside = True
                            for a in range(g):
                                c2 = box_lo[a] + box_hi[a]
                                if c2 < 2 * lo[j, a] or c2 > 2 * hi[j, a]:
                                    inside = False
                                    break
                            if inside:
                                ok = True
                                break
                if not ok:
                    continue
                touch = _contact_reference_area(lo, hi, p, box_lo, box_hi, new_ext)
                if found:
                    if c == best_cost:
                        if touch < best_touch:
                            continue
                        if touch == best_touch:
                            # ep's order of the rest: bottom, top, the other coordinates from axis g - 1 down
                            key_new = False
                            if box_lo[g] != best_pos[g]:
                                key_new = box_lo[g] < best_pos[g]
                            elif box_hi[g] != best_pos[g] + orient[best_r, g]:
                                key_new = box_hi[g] < best_pos[g] + orient[best_r, g]
                            else:
                                for a in range(g - 1, -1, -1):
                                    if box_lo[a] != best_pos[a]:
                                        key_new = box_lo[a] < best_pos[a]
                                        break
                            if not key_new:
                                continue
                found = True
                best_cost, best_touch, best_r = c, touch, r
                for a in range(d):
                    best_pos[a] = box_lo[a]
        n_e = _place(found, best_pos, orient, best_r, lo, hi, ext, out_pos, out_size, t, p, eps, n_e, new)
        p += 1
    return out_pos, out_size


def _reference(items, pos, size, placed, support):
    """``contact_complete`` with the reference kernel: the same item order, then the kernel on the rest."""
    items = np.asarray(items, dtype=np.int64)
    n, d = items.shape
    lo = np.ascontiguousarray(np.asarray(pos, dtype=np.int64)[placed])
    sz = np.ascontiguousarray(np.asarray(size, dtype=np.int64)[placed])
    free = np.ones(n, np.bool_)
    free[placed] = False
    rest = np.flatnonzero(free)
    vol = np.prod(items[rest], axis=1).astype(np.float64)
    srt = -np.sort(-items[rest], axis=1)
    rest = rest[np.lexsort((rest, -srt[:, 0], -vol))]
    out_pos, out_size = np.empty((n, d), np.int64), np.empty((n, d), np.int64)
    out_pos[placed], out_size[placed] = lo, sz
    if len(rest):
        out_pos[rest], out_size[rest] = _contact_kernel_reference(np.ascontiguousarray(items[rest]), lo, lo + sz, support)
    return out_pos, out_size


def _episode_leaves(items, dim, rng, support):
    env = BinPackEnv.sized_for(dim, len(items), support=support)
    env.reset(options={"items": items})
    out = []
    for _ in range(len(items)):
        s = env.get_state()
        placed = np.flatnonzero(s.placed)
        placed = placed[np.argsort(s.order[placed], kind="stable")]
        out.append((from_internal(s.pos, dim), from_internal(s.size, dim), placed))
        env.step(int(rng.integers(env.action_masks().sum())))
    return out


def _assert_same(items, leaves, support):
    for pos, size, placed in leaves:
        got = contact_complete(items, pos, size, placed, support=support)
        want = _reference(items, pos, size, placed, support)
        assert got[0].tolist() == want[0].tolist() and got[1].tolist() == want[1].tolist()
    assert check_packing(items, *got, support=support) == []


# sides 1..4 make many equal rotations (cubes, squares) and exact ties between moves
small_items = st.integers(2, 3).flatmap(
    lambda d: st.lists(st.tuples(*[st.integers(1, 4)] * d), min_size=1, max_size=12).map(lambda x: np.array(x, np.int64))
)


@settings(max_examples=60, deadline=None)
@given(items=small_items, seed=st.integers(0, 10_000), env_support=st.booleans(), support=st.booleans())
def test_kernel_matches_the_reference_on_arbitrary_items(items, seed, env_support, support):
    support = support and env_support  # a leaf of an env without support need not be supported
    _assert_same(items, _episode_leaves(items, items.shape[1], np.random.default_rng(seed), env_support), support)


@pytest.mark.parametrize(("dim", "n"), [(2, 30), (2, 50), (3, 20), (3, 50)])
@pytest.mark.parametrize("support", [True, False])
def test_kernel_matches_the_reference_at_side_30(dim, n, support):
    rng = np.random.default_rng(100 * dim + n)
    items = generate(dim, n, 30, rng)
    _assert_same(items, _episode_leaves(items, dim, rng, support), support)


def test_the_kernel_takes_a_prefix_in_any_order():
    """The polish (:mod:`sb3_r2.baselines.polish`) hands the kernel kept items bottom up, not in placement order."""
    rng = np.random.default_rng(7)
    items = generate(3, 20, 10, rng)
    pos, size = contact_complete(items, np.zeros_like(items), np.zeros_like(items), np.zeros(0, np.int64))
    keep = np.sort(rng.choice(20, 12, replace=False))
    keep = keep[pos[keep, 2] == 0]  # on the floor: a prefix that stands in any order
    lo, hi = np.ascontiguousarray(pos[keep][::-1]), np.ascontiguousarray((pos + size)[keep][::-1])
    todo = np.ascontiguousarray(np.delete(items, keep, axis=0))
    got = _contact_kernel(todo, lo, hi, True)
    want = _contact_kernel_reference(todo, lo, hi, True)
    assert got[0].tolist() == want[0].tolist() and got[1].tolist() == want[1].tolist()

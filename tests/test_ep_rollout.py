"""The ep roll-out's single numba kernel (:func:`sb3_r2.baselines.ep_rollout.ep_complete`) gives exactly the
packings of the numpy/numba version it replaced, kept here as :func:`_ep_complete_reference`, on reachable leaves:
states of random legal episodes of :class:`~sb3_r2.envs.binpack.BinPackEnv` and prefixes of ``ep``'s own greedy,
2D and 3D, with and without support."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_r2.baselines.ep_rollout import EpRollout, ep_complete
from sb3_r2.baselines.extreme_points import _keys, _moves_kernel, _points_kernel, ep_pack, item_orders
from sb3_r2.envs import check_packing
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import from_internal, orientations


def _ep_complete_reference(items, pos, size, placed, *, support=True):
    """``ep_complete`` as it was before the single kernel (commit db7c0b5), verbatim."""
    items = np.asarray(items, dtype=np.int64)
    n, d = items.shape
    placed = np.asarray(placed, dtype=np.int64)
    lo = np.ascontiguousarray(np.asarray(pos, dtype=np.int64)[placed])
    hi = lo + np.asarray(size, dtype=np.int64)[placed]
    eps = np.zeros((1, d), np.int64)
    for k in range(1, len(placed) + 1):
        eps = _points_kernel(lo[:k], hi[:k], eps)
    ext = hi.max(axis=0) if len(placed) else np.zeros(d, np.int64)
    rest = np.setdiff1d(np.arange(n), placed)
    vol = np.prod(items[rest], axis=1).astype(np.float64)
    srt = -np.sort(-items[rest], axis=1)
    rest = rest[np.lexsort((rest, -srt[:, 0], -vol))]
    out_pos = np.empty((n, d), np.int64)
    out_size = np.empty((n, d), np.int64)
    out_pos[placed], out_size[placed] = lo, hi - lo
    for i in rest:
        orient = orientations(items[i])
        mp, o_idx = _moves_kernel(lo, hi, eps, orient, support)
        if len(mp) == 0:
            mp = np.zeros((1, d), np.int64)
            mp[0, 0] = ext[0]
            o_idx = np.zeros(1, np.int64)
        keys = _keys(mp, orient[o_idx], ext)
        j = int(np.lexsort([o_idx, *keys[::-1]])[0])
        p, s = mp[j], orient[o_idx[j]]
        lo = np.vstack([lo, p[None]])
        hi = np.vstack([hi, (p + s)[None]])
        ext = np.maximum(ext, p + s)
        eps = _points_kernel(lo, hi, eps)
        out_pos[i], out_size[i] = p, s
    return out_pos, out_size


def _episode_leaves(items, dim, rng, support):
    """``ep_complete``'s arguments at every state of one random legal episode (as :class:`EpRollout` builds them)."""
    env = BinPackEnv.sized_for(dim, len(items), support=support)
    env.reset(options={"items": items})
    out = []
    for _ in range(len(items)):
        st_ = env.get_state()
        placed = np.flatnonzero(st_.placed)
        placed = placed[np.argsort(st_.order[placed], kind="stable")]
        out.append((from_internal(st_.pos, dim), from_internal(st_.size, dim), placed))
        env.step(int(rng.integers(env.action_masks().sum())))
    return out


def _greedy_leaves(items, support):
    """Every prefix of ``ep``'s own first-start greedy."""
    order = item_orders(items, 1, 0)[0]
    pos, size = ep_pack(items, order, support=support)
    return [(pos, size, order[:k]) for k in range(len(items))]


def _assert_same(items, leaves, support):
    for pos, size, placed in leaves:
        got = ep_complete(items, pos, size, placed, support=support)
        want = _ep_complete_reference(items, pos, size, placed, support=support)
        assert got[0].dtype == np.int64 and got[1].dtype == np.int64
        assert got[0].tolist() == want[0].tolist() and got[1].tolist() == want[1].tolist()


# sides 1..4 make many equal rotations (cubes, squares) and exact ties between moves
small_items = st.integers(2, 3).flatmap(
    lambda d: st.lists(st.tuples(*[st.integers(1, 4)] * d), min_size=1, max_size=12).map(lambda x: np.array(x, np.int64))
)


@settings(max_examples=60, deadline=None)
@given(items=small_items, seed=st.integers(0, 10_000), env_support=st.booleans(), support=st.booleans())
def test_kernel_matches_the_reference_on_arbitrary_items(items, seed, env_support, support):
    # a leaf played without support completed with it (and the other way round) too: other points, same rules
    dim = items.shape[1]
    _assert_same(items, _episode_leaves(items, dim, np.random.default_rng(seed), env_support), support)


@settings(max_examples=40, deadline=None)
@given(
    dim=st.integers(2, 3), n=st.integers(1, 20), side=st.integers(3, 12), seed=st.integers(0, 10_000), support=st.booleans()
)
def test_kernel_matches_the_reference_on_generated_instances(dim, n, side, seed, support):
    items = generate(dim, min(n, side**dim), side, seed)
    _assert_same(items, _episode_leaves(items, dim, np.random.default_rng(seed), support), support)
    _assert_same(items, _greedy_leaves(items, support), support)


@pytest.mark.parametrize(("dim", "n", "support"), [(3, 30, True), (3, 30, False), (2, 30, True), (2, 30, False)])
def test_kernel_matches_the_reference_at_side_30(dim, n, support):
    rng = np.random.default_rng(dim * 100 + n + support)
    items = generate(dim, n, 30, rng)
    leaves = _episode_leaves(items, dim, rng, support)
    _assert_same(items, leaves[::3], support)
    _assert_same(items, _greedy_leaves(items, support)[::5], support)


def test_full_packing_and_rollout_are_unchanged():
    items = generate(3, 8, 10, 3)
    env = BinPackEnv.sized_for(3, 8)
    env.reset(options={"items": items})
    while not env.get_state().placed.all():
        env.step(0)
    pos, size = env.packing()
    got = ep_complete(items, pos, size, np.argsort(env.get_state().order))  # nothing left: the packing as it is
    assert got[0].tolist() == pos.tolist() and got[1].tolist() == size.tolist()
    st_ = env.get_state()
    one = EpRollout(3)
    one([st_], np.zeros(1))
    assert check_packing(items, *one.best_for(st_.inst)[1:]) == []

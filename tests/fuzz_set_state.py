"""Child process of ``test_env_state_safety.py``: feed ``set_state`` foreign and mangled states, then use them.

Run as a script so that a memory fault kills this process, not pytest. Through ``set_state`` every call
must either succeed or raise ``ValueError``/``TypeError``/``RuntimeError``; anything else, or a crash,
fails the parent test. With ``bypass`` the state is put in place without ``set_state``'s checks, so that
the kernels get it as is: then any Python exception is fine, only a crash is not. Prints
``ok <examples> <accepted>`` at the end (``accepted``: states that ``set_state`` let through).
"""

from __future__ import annotations

import sys

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_r2.envs import BinPackEnv

CLEAN = (ValueError, TypeError, RuntimeError)
CONFIGS = [
    dict(dim=d, n_items=n, support=s, max_candidates=k)
    for d in (2, 3)
    for n in (1, 5, 12)
    for s in (True, False)
    for k in (None, 1, 2, 7)
]
_envs: dict[int, BinPackEnv] = {}
_count = 0
_accepted = 0


def env(i: int) -> BinPackEnv:
    if i not in _envs:
        _envs[i] = BinPackEnv(**CONFIGS[i])
    return _envs[i]


def mangle(state, field: int, how: int, rng: np.random.Generator, keep_type: bool):
    """Replace one array of the state (or of its instance) by a truncated, grown, retyped or scrambled copy.

    :param keep_type: keep dtype and number of dimensions (which the kernels would otherwise be compiled
        for anew, seconds each): truncated, grown and scrambled copies only.
    """
    if keep_type and how in (2, 4):
        how = 3
    inst_fields = ["items", "dims_sorted", "o_size", "o_item", "cls", "volumes"]
    names = list(state._fields[1:]) + inst_fields
    name = names[field % len(names)]
    holder = state.inst if name in inst_fields else state
    a = getattr(holder, name)
    if isinstance(a, np.ndarray):
        if how == 0:
            b = a[: max(0, len(a) - 1 - int(rng.integers(3)))] if a.ndim else a
        elif how == 1:
            b = np.concatenate([a, a]) if a.ndim else a
        elif how == 2:
            b = a.astype(np.float64) if a.dtype != np.float64 else a.astype(np.int64)
        elif how == 3:
            b = rng.integers(-3, 40, size=a.shape).astype(a.dtype) if a.size else a
        else:
            b = a.reshape(-1)
    else:
        b = [None, -1, 10**6, 2.5, "x"][how % 5]
    if holder is state:
        return state._replace(**{name: b})
    import dataclasses

    return state._replace(inst=dataclasses.replace(state.inst, **{name: b}))


@settings(max_examples=int(sys.argv[1]) if len(sys.argv) > 1 else 150, deadline=None, database=None, derandomize=True,
          suppress_health_check=list(HealthCheck))  # fmt: skip
@given(
    src=st.integers(0, len(CONFIGS) - 1),
    dst=st.integers(0, len(CONFIGS) - 1),
    seed=st.integers(0, 1000),
    steps=st.integers(0, 6),
    mangles=st.lists(st.tuples(st.integers(0, 30), st.integers(0, 4)), max_size=2),
    bypass=st.booleans(),
    same=st.booleans(),
)
def fuzz(src, dst, seed, steps, mangles, bypass, same):
    global _count, _accepted
    _count += 1
    rng = np.random.default_rng(seed)
    a = env(src)
    a.reset(seed=seed)
    for _ in range(steps):
        legal = np.flatnonzero(a.action_masks())
        if not legal.size:
            break
        a.step(int(rng.choice(legal)))
    state = a.get_state()
    for field, how in mangles:
        state = mangle(state, field, how, rng, keep_type=bypass)
    b = env(src if same else dst)
    b.reset(seed=seed)
    clean = Exception if bypass else CLEAN
    if bypass:
        b._s = state
    else:
        try:
            b.set_state(state)
        except CLEAN:
            return
        _accepted += 1
    for op in ("observe", "action_masks", "step", "random_playout", "candidates", "packing"):
        try:
            if op == "step":
                legal = np.flatnonzero(b.action_masks())
                if legal.size:
                    b.step(int(legal[0]))
            elif op == "random_playout":
                b.random_playout(state, rng)
            else:
                getattr(b, op)()
        except clean:
            pass


if __name__ == "__main__":
    fuzz()
    print(f"ok {_count} {_accepted}")

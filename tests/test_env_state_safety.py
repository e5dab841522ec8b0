"""``set_state`` refuses foreign and inconsistent states, and the numba kernels never touch memory outside
their arrays, whatever they are given (issue 19, item 2).

Whatever could crash the interpreter runs in a child process, so that a memory fault fails the test instead
of killing pytest.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from sb3_r2.envs import BinPackEnv
from sb3_r2.envs.geometry import candidate_placements, observation_features

HERE = os.path.dirname(os.path.abspath(__file__))


def run_child(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=timeout)


def state_of(steps: int = 0, **kwargs):
    env = BinPackEnv(**kwargs)
    env.reset(seed=0)
    for _ in range(steps):
        env.step(0)
    return env.get_state()


def test_state_with_more_candidates_than_k_is_refused_in_a_child():
    # the reported crash: a 10-item state (dozens of candidates) in an env with max_candidates=2, then observe()
    p = run_child(
        """
        from sb3_r2.envs import BinPackEnv
        a = BinPackEnv(dim=3, n_items=10)
        a.reset(seed=0)
        b = BinPackEnv(dim=3, n_items=10, max_candidates=2)
        b.reset(seed=0)
        try:
            b.set_state(a.get_state())
        except ValueError as e:
            print("refused:", e)
        for _ in range(20):
            b.observe()
        print("alive")
        """
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert "refused: state: made with max_candidates=272, this env has 2" in p.stdout
    assert "alive" in p.stdout


@pytest.mark.parametrize(
    "src, dst, match",
    [
        (dict(dim=3, n_items=30), dict(dim=3, n_items=5), "30 items, this env holds 1 to 5"),
        (dict(dim=3, n_items=5), dict(dim=2, n_items=5), "this env is 2D, the state has 3D items"),
        (dict(dim=2, n_items=5), dict(dim=3, n_items=5), "this env is 3D, the state has 2D items"),
        (dict(dim=3, n_items=5, support=False), dict(dim=3, n_items=5), "support=False, this env has support=True"),
        (dict(dim=2, n_items=5), dict(dim=2, n_items=5, max_candidates=500), "max_candidates=72, this env has 500"),
    ],
)
def test_foreign_states_are_refused(src, dst, match):
    env = BinPackEnv(**dst)
    env.reset(seed=0)
    before = env.get_state()
    with pytest.raises(ValueError, match=match):
        env.set_state(state_of(**src))
    assert env.get_state() is before


def test_states_of_an_equal_configuration_and_fewer_items_are_accepted():
    env = BinPackEnv(dim=3, n_items=10)
    env.reset(seed=0)
    env.set_state(state_of(2, dim=3, n_items=10))  # another env of the same configuration
    env.observe()
    small = BinPackEnv(dim=3, n_items=10)
    small.reset(options={"items": [[1, 2, 3], [2, 2, 2]]})
    env.set_state(small.get_state())  # reset(options={"items": ...}) plays fewer items in the same env
    env.step(0)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("placed", np.zeros(3, bool), "placed must be a bool array of shape"),
        ("pos", np.zeros((5, 3), np.int64), "pos must be a int64 array of shape"),
        ("size", np.zeros((6, 2), np.int64), "size must be"),
        ("order", np.zeros(6), "order must be a int64 array"),
        ("extents", np.zeros(2, np.int64), "extents must be"),
        ("cand_row", np.zeros((2, 2), np.int64), "cand_row must be a 1-D int64 array"),
        ("cand_pos", np.zeros((1, 3), np.int64), "cand_pos must be"),
        ("cand_ext", np.zeros((1, 3), np.int32), "cand_ext must be"),
        ("t", 9, r"step t=9 is not an integer in \[0, 6\]"),
        ("t", 1.5, "step t=1.5"),
        ("cand_row", np.zeros(0, np.int64), "0 candidates at step 1 of 6"),
    ],
)
def test_inconsistent_states_are_refused(field, value, match):
    env = BinPackEnv(dim=3, n_items=6)
    s = state_of(1, dim=3, n_items=6)
    if field == "cand_row" and value.ndim == 1:
        s = s._replace(cand_pos=np.zeros((0, 3), np.int64), cand_ext=np.zeros((0, 3), np.int64))
    with pytest.raises(ValueError, match=match):
        env.set_state(s._replace(**{field: value}))


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("o_item", np.array([0, 1, 99]), "o_size must be"),
        ("cls", np.full(6, 7, np.int64), "shape classes out of range"),
        ("dims_sorted", np.zeros((6, 2)), "dims_sorted must be"),
        ("volumes", np.zeros(6, np.int64), "volumes must be"),
    ],
)
def test_inconsistent_instances_are_refused(field, value, match):
    env = BinPackEnv(dim=3, n_items=6)
    s = state_of(dim=3, n_items=6)
    with pytest.raises(ValueError, match=match):
        env.set_state(s._replace(inst=dataclasses.replace(s.inst, **{field: value})))
    with pytest.raises(TypeError, match="expected the env's instance record"):
        env.set_state(s._replace(inst=(1, 2)))
    with pytest.raises(TypeError, match="expected a BinPackState"):
        env.set_state(tuple(s))


def test_orientation_rows_out_of_range_are_refused():
    env = BinPackEnv(dim=3, n_items=6)
    s = state_of(dim=3, n_items=6)
    o_item = s.inst.o_item.copy()
    o_item[-1] = 6
    with pytest.raises(ValueError, match="orientation table out of range"):
        env.set_state(s._replace(inst=dataclasses.replace(s.inst, o_item=o_item)))


def test_random_playout_checks_its_state():
    env = BinPackEnv(dim=3, n_items=5)
    with pytest.raises(ValueError, match="30 items"):
        env.random_playout(state_of(dim=3, n_items=30), np.random.default_rng(0))


def test_kernels_refuse_inconsistent_inputs_instead_of_writing_past_their_arrays():
    # in a child: on unsafe kernels these calls corrupt the heap of the process that makes them
    code = f"import sys\nsys.path.insert(0, {HERE!r})\nimport test_env_state_safety as t\nt.kernel_checks()\nprint('ok')"
    p = run_child(code)
    assert p.returncode == 0 and p.stdout.split()[-1:] == ["ok"], f"exit status {p.returncode}: {p.stderr[-3000:]}"


def kernel_checks() -> None:
    """The kernels called directly, past every Python-side check: each of these wrote or read out of bounds before."""
    s = state_of(2, dim=3, n_items=10)
    i = s.inst
    args = (i.dims_sorted, s.placed, s.pos, s.size, s.cand_row, s.cand_pos, s.cand_ext, i.o_size, i.o_item, i.volumes)
    kw = dict(placed_volume=s.placed_volume, t=s.t, total_volume=i.total_volume, scale=i.scale, dim=3)
    observation_features(*args, **kw, n_slots=10, k_slots=len(s.cand_row))  # the consistent call works
    for n_slots, k_slots in ((10, 2), (5, 1000)):
        with pytest.raises(ValueError, match="more items or candidates than observation slots"):
            observation_features(*args, **kw, n_slots=n_slots, k_slots=k_slots)
    bad_rows = s.cand_row.copy()
    bad_rows[0] = len(i.o_size)
    with pytest.raises(ValueError, match="out of range"):
        observation_features(*args[:4], bad_rows, *args[5:], **kw, n_slots=10, k_slots=1000)
    with pytest.raises(ValueError, match="must be"):
        observation_features(*args[:5], s.cand_pos[:1], *args[6:], **kw, n_slots=10, k_slots=1000)

    cls = i.cls.copy()
    cls[0] = 10
    with pytest.raises(ValueError, match="shape class"):
        candidate_placements(s.pos, s.size, s.placed, i.o_size, i.o_item, cls)
    o_item = i.o_item.copy()
    o_item[0] = -1
    with pytest.raises(ValueError, match="names an item"):
        candidate_placements(s.pos, s.size, s.placed, i.o_size, o_item, i.cls)
    with pytest.raises(ValueError, match="disagree in shape"):
        candidate_placements(s.pos[:5], s.size, s.placed, i.o_size, i.o_item, i.cls)
    pos = s.pos.copy()
    pos[s.placed.argmax(), 1] = -4  # a negative far face indexed the y table
    with pytest.raises(ValueError, match="negative position"):
        candidate_placements(pos, s.size, s.placed, i.o_size, i.o_item, i.cls)


def test_fuzzed_foreign_and_mangled_states_never_crash():
    """Hypothesis over states from envs of other dims, sizes, K and support, with truncated, grown, retyped
    and scrambled arrays, then observe/step/action_masks/random_playout (``tests/fuzz_set_state.py``)."""
    p = subprocess.run(
        [sys.executable, os.path.join(HERE, "fuzz_set_state.py"), "200"], capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, f"exit status {p.returncode}: {p.stderr[-3000:]}"
    ok, examples, accepted = p.stdout.split()[-3:]
    assert ok == "ok" and int(examples) == 200
    assert int(accepted) > 10  # enough states got through set_state to exercise the kernels


def test_a_step_count_that_disagrees_with_the_placed_items_is_refused():
    """A forged ``t`` used to end the episode early with a wrong reward (0.667 with 7 of 10 items placed)."""
    env = BinPackEnv(dim=2, n_items=10)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="0 items placed at step 3"):
        env.set_state(env.get_state()._replace(t=3))


def test_the_terminal_reward_is_recomputed_from_the_placements():
    """Forged candidate extents (all zero) used to divide by zero; the reward is C*/C of what is packed."""
    from sb3_r2.envs import packing_reward

    env = BinPackEnv(dim=2, n_items=10)
    env.reset(seed=0)
    items = env.items.copy()
    for _ in range(9):
        env.step(0)
    s = env.get_state()
    env.set_state(s._replace(cand_ext=np.zeros_like(s.cand_ext)))
    _, reward, terminated, _, _ = env.step(0)
    pos, size = env.packing()
    assert terminated and reward == pytest.approx(packing_reward(items, pos, size))


def test_a_candidate_that_places_a_placed_item_again_is_refused():
    env = BinPackEnv(dim=3, n_items=5)
    env.reset(seed=1)
    s = env.get_state()
    env.step(0)
    placed_row = s.cand_row[0]
    t = env.get_state()
    env.set_state(t._replace(cand_row=np.full_like(t.cand_row, placed_row)))
    with pytest.raises(ValueError, match="placed already"):
        env.step(0)


def test_an_unknown_reset_option_is_refused():
    env = BinPackEnv(dim=2, n_items=4)
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['instanc'\]"):
        env.reset(options={"instanc": 1})

"""Bad environment arguments and reset options give one clear error at once (issue 19, item 9, env part)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sb3_r2.envs import BinPackEnv
from sb3_r2.envs.binpack import MAX_CANDIDATES
from sb3_r2.envs.instances import InstanceSet


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(side=0), ValueError, "side must be a positive integer, got 0"),
        (dict(side=-3), ValueError, "side must be a positive integer"),
        (dict(side=2.5), ValueError, "side must be a positive integer"),
        (dict(n_items=0), ValueError, "n_items must be a positive integer"),
        (dict(n_items=2.5), ValueError, "n_items must be a positive integer"),
        (dict(n_items=True), ValueError, "n_items must be a positive integer"),
        (dict(n_items=2000), ValueError, r"n_items must be at most side\*\*dim = 1000"),
        (dict(support="no"), TypeError, "support must be True or False, got 'no'"),
        (dict(support=1), TypeError, "support must be True or False"),
        (dict(support=None), TypeError, "support must be True or False"),
        (dict(max_candidates=10**9), ValueError, rf"max_candidates must be an integer in \[1, {MAX_CANDIDATES}\]"),
        (dict(max_candidates=0), ValueError, "max_candidates must be an integer"),
        (dict(max_candidates=2.5), ValueError, "max_candidates must be an integer"),
        (dict(dim=2.0), ValueError, "dim must be 2 or 3"),
        (dict(instances=[]), ValueError, "instances is empty"),
        (dict(instances=InstanceSet(3, [])), ValueError, "instances is empty"),
        (dict(instances=5), TypeError, "instances must be an InstanceSet, a path or a list of item arrays"),
        (dict(instances=[[[1, 2, 0]]]), ValueError, r"instances\[0\].*item 0"),  # named, whatever the wording
    ],
)
def test_bad_arguments_fail_at_once_with_one_clear_line(kwargs, error, match):
    t0 = time.perf_counter()
    with pytest.raises(error, match=match) as e:
        BinPackEnv(**{"dim": 3, "n_items": 10, **kwargs})
    assert "\n" not in str(e.value)
    assert time.perf_counter() - t0 < 1.0  # max_candidates=10**9 ran 36 s into a MemoryError


def test_side_is_checked_before_n_items():
    with pytest.raises(ValueError, match="side"):
        BinPackEnv(dim=2, n_items=5, side=0)


def test_numpy_integers_and_bools_are_accepted():
    kwargs = dict(n_items=np.int32(4), side=np.int64(5), support=np.bool_(False), max_candidates=np.int64(9))
    env = BinPackEnv(dim=np.int64(2), **kwargs)
    env.reset(seed=0)
    assert (env.dim, env.n_items, env.side, env.support, env.max_candidates) == (2, 4, 5, False, 9)


def test_observe_before_reset():
    with pytest.raises(RuntimeError, match=r"call reset\(\) before observe\(\)"):
        BinPackEnv(dim=2).observe()


@pytest.mark.parametrize("instance", [5, -1, 3, 1.7, 1.0, None, "1", True])
def test_bad_instance_index(instance):
    # 5 wrapped round to 2, 1.7 was truncated to 1, None gave a TypeError from int()
    env = BinPackEnv(dim=2, instances=[[[1, 2]], [[2, 2]], [[3, 1]]])
    with pytest.raises(ValueError, match=r"options\['instance'\] must be an integer in \[0, 3\), got"):
        env.reset(options={"instance": instance})


def test_instance_index_picks_and_default_cycles():
    env = BinPackEnv(dim=2, instances=[[[1, 2]], [[2, 2]], [[3, 1]]])
    env.reset(options={"instance": np.int64(2)})
    assert env.items.tolist() == [[3, 1]]
    env.reset()
    assert env.items.tolist() == [[1, 2]]  # after 2 comes 0


def test_instance_option_without_instances():
    with pytest.raises(ValueError, match=r"options\['instance'\] needs an environment built with instances"):
        BinPackEnv(dim=2).reset(options={"instance": 0})


def test_options_must_be_a_dict():
    with pytest.raises(TypeError, match="options must be a dict"):
        BinPackEnv(dim=2).reset(options=[("items", [[1, 1]])])

"""Random and thread state that a resumed or reproduced run needs, as plain JSON and context managers."""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import torch as th

__all__ = ["generator_from_state", "torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int | None):
    """Run the block on ``n`` torch CPU threads (``None``: as set), then restore the count."""
    before = th.get_num_threads()
    if n is None or n == before:
        yield
        return
    th.set_num_threads(n)
    try:
        yield
    finally:
        th.set_num_threads(before)


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A numpy generator in the bit-generator ``state`` (``Generator.bit_generator.state``)."""
    name = state["bit_generator"]
    if name not in {"PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"}:
        raise ValueError(f"unknown bit generator {name!r}")
    bit_generator = getattr(np.random, name)()
    bit_generator.state = state
    return np.random.Generator(bit_generator)

"""How large a model's files may be, from the model's own settings, so that a crafted file is refused before it is
read rather than after it has filled the memory.

* A model zip's tensors: the network its settings describe is built on torch's ``meta`` device (shapes only, no
  memory), which gives its size in bytes; ``policy.pth`` holds that many, ``policy.optimizer.pth`` about twice as
  many (Adam's two moments), so no member may decompress to more than
  :data:`~sb3_r2.common.serialization.TENSOR_ROOM` times it (:func:`~sb3_r2.common.serialization.check_member_sizes`).
  A network above :data:`MAX_NETWORK_BYTES` is refused outright.
* A replay ``D``: at most ``replay_games`` games of at most ``N`` moves (the items or cities of ``item_features``),
  each of at most ``K`` candidates (:func:`replay_bytes_bound`).
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces

__all__ = ["MAX_NETWORK_BYTES", "network_bytes", "replay_bytes_bound"]

#: Largest network a model file may describe (the shipped ones are about 0.4 MB; the paper's is smaller still).
MAX_NETWORK_BYTES = 2**30


def network_bytes(policy_class: Any, observation_space: Any, action_space: Any, policy_kwargs: Any, src: str) -> int:
    """Bytes of the parameters of ``policy_class(observation_space, action_space, ..., **policy_kwargs)``, built on
    the ``meta`` device (nothing allocated, no random number drawn).

    :raises ValueError: the settings build no network, or one above :data:`MAX_NETWORK_BYTES`; one line naming ``src``.
    """
    try:
        with th.device("meta"):
            policy = policy_class(observation_space, action_space, lambda _: 1e-3, **(policy_kwargs or {}))
        n = sum(p.numel() * p.element_size() for p in policy.parameters())
    except (TypeError, ValueError, RuntimeError, AttributeError, KeyError, IndexError) as e:
        raise ValueError(f"{src}: bad setting: its network cannot be built ({type(e).__name__}: {str(e)[:120]})") from None
    if n > MAX_NETWORK_BYTES:
        raise ValueError(
            f"{src}: its settings describe a network of {n / 2**30:.1f} GiB, above the largest supported, "
            f"{MAX_NETWORK_BYTES // 2**30} GiB"
        )
    return int(n)


def replay_bytes_bound(observation_space: Any, replay_games: int) -> int | None:
    """Most bytes the arrays of a replay of a model with these settings can hold, or ``None`` when its observation
    is not a candidate set with item features (the file's own headers are still checked)."""
    if not isinstance(observation_space, spaces.Dict):
        return None
    obs = observation_space.spaces
    if "actions" not in obs or "item_features" not in obs:
        return None
    k, f = obs["actions"].shape
    n, fi = obs["item_features"].shape
    moves = replay_games * n
    rows = moves * k
    # float32 features, a bool mask and a float32 policy per candidate; per move its count, its item features
    return int(rows * (4 * f + 5) + moves * (8 + 4 * n * fi) + replay_games * 16 + 2**20)

"""The search protocol: what an environment offers so that tree search can explore it.

An env is *searchable* when it implements :class:`SearchableEnv`. States are opaque snapshots that the
search stores in tree nodes and restores before stepping, so they must be cheap and must not change after
:meth:`SearchableEnv.get_state` returns them (``BinPackEnv`` states are immutable, so both calls are
O(1)). Envs that do not implement it can still be searched through :func:`sb3_r2.common.protocol.is_searchable`'s
fallback in the search code, which deep-copies the env (fine for small envs, slow for big ones).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["SearchableEnv", "is_searchable"]


@runtime_checkable
class SearchableEnv(Protocol):
    """A single-player episodic env with a ``Discrete`` action space that tree search can explore."""

    def get_state(self) -> Any:
        """Return a snapshot of the current state; it must stay valid after further steps."""

    def set_state(self, state: Any) -> None:
        """Restore a snapshot returned by :meth:`get_state`."""

    def action_masks(self) -> np.ndarray:
        """Legal actions of the current state, shape ``(K,)`` bool."""

    def observe(self) -> Any:
        """Observation of the current state (as ``reset``/``step`` return it)."""

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Gymnasium step."""


def is_searchable(env: Any) -> bool:
    """``True`` if ``env`` (unwrapped) implements :class:`SearchableEnv`."""
    return isinstance(getattr(env, "unwrapped", env), SearchableEnv)

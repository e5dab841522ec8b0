"""A TSP network that sees all the cities: the attention model of Kool, van Hoof and Welling (2019, "Attention,
Learn to Solve Routing Problems!", sec. 3), as an R2Zero policy with :class:`~sb3_r2.r2zero.policies.SetPolicy`'s
interface (``R2Zero("TSPAttentionPolicy", env)``; the search and ``solve`` use it unchanged).

1. **Encoder**: every city row of ``obs["item_features"]`` (``x, y``, visited, current, start; rows of the
   instance's cities, padding excluded) is embedded linearly, then ``n_encoder_layers`` pre-norm transformer blocks
   of self-attention among all the cities (visited ones included: the geometry of the whole instance).
2. **Context** (Kool et al.'s decoder query): the mean city embedding, the current city's and the first city's
   (``W_c [h_graph; h_current; h_first]``), then one multi-head *glimpse* over the unvisited cities.
3. **Logits**: the glimpse's compatibility with every unvisited city's key, clipped as Kool et al. do
   (``C tanh(q k / sqrt(E))``, ``C = 10``). A city's key is its encoder embedding plus an embedding of its candidate
   row ``obs["actions"]`` (distances to the current and first city, the detour, ...), which the set network reads.
   **Value**: an MLP of ``[h_graph; glimpse]``, ``tanh`` (ranked rewards are ``±1``).

Every step is equivariant in the order of the cities: permuting the rows of the observation permutes the logits
and leaves the value unchanged (``tests/test_tsp_attention.py``). Invalid logits are ``finfo.min`` (finite), as in
:class:`~sb3_r2.r2zero.policies.SetNetwork`. Leaf evaluation runs the torch network under ``no_grad``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_r2.r2zero.attention import ITEM_KEY, _SelfBlock, _softmax
from sb3_r2.r2zero.policies import SetPolicy, _mlp

__all__ = ["CITY_COLUMNS", "TSPAttentionNetwork", "TSPAttentionPolicy"]

#: columns of ``obs["item_features"]`` the network reads (:data:`sb3_r2.envs.tsp.features.CITY_FEATURES`)
CITY_COLUMNS = {"visited": 2, "current": 3, "start": 4}
#: Kool et al.'s logit clipping ``C``
LOGIT_CLIP = 10.0


class TSPAttentionNetwork(nn.Module):
    """Kool et al.'s encoder and single-step decoder (see the module docstring).

    :param n_features: candidate features per city (``obs["actions"]`` columns).
    :param n_city_features: city features (``obs["item_features"]`` columns, at least 5).
    :param embed_dim: token width ``E`` (a multiple of ``n_heads``).
    :param n_heads: attention heads.
    :param n_encoder_layers: self-attention blocks among the cities.
    :param head_dim: hidden width of the value head.
    :param activation_fn: activation class.
    :param squash_value: ``tanh`` on the value.
    """

    def __init__(
        self,
        n_features: int,
        n_city_features: int,
        *,
        embed_dim: int = 128,
        n_heads: int = 8,
        n_encoder_layers: int = 3,
        head_dim: int = 128,
        activation_fn: type[nn.Module] = nn.ReLU,
        squash_value: bool = True,
    ) -> None:
        super().__init__()
        if embed_dim % n_heads:
            raise ValueError(f"embed_dim {embed_dim} must be a multiple of n_heads {n_heads}")
        if n_city_features < 5:
            raise ValueError(f"the city rows need at least 5 features (x, y, visited, current, start), got {n_city_features}")
        self.n_heads = n_heads
        self.city_embed = nn.Linear(n_city_features, embed_dim)
        self.cand_embed = _mlp([n_features, embed_dim], activation_fn)
        self.blocks = nn.ModuleList(_SelfBlock(embed_dim, n_heads, activation_fn) for _ in range(n_encoder_layers))
        self.norm = nn.LayerNorm(embed_dim)
        self.context = nn.Linear(3 * embed_dim, embed_dim)
        self.glimpse_kv = nn.Linear(embed_dim, 2 * embed_dim)
        self.glimpse_out = nn.Linear(embed_dim, embed_dim)
        self.logit_key = nn.Linear(embed_dim, embed_dim)
        self.value_head = nn.Sequential(nn.Linear(2 * embed_dim, head_dim), activation_fn(), nn.Linear(head_dim, 1))
        self.squash_value = squash_value

    def forward(self, actions: th.Tensor, mask: th.Tensor, cities: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """:param actions: candidate features ``(B, M, F)`` (``M <= K``: slots after the last valid one may be cut).
        :param mask: unvisited cities ``(B, M)`` (bool, or float > 0.5).
        :param cities: city features ``(B, K, Fi)``.
        :return: ``(logits (B, M), value (B,))``; invalid logits are ``finfo.min``.
        """
        mask = mask > 0.5 if mask.dtype != th.bool else mask
        b, m = mask.shape
        cities = cities.float()
        k = cities.shape[1]
        unvisited = th.zeros(b, k, dtype=th.bool, device=mask.device)
        unvisited[:, :m] = mask
        # the instance's cities: visited or unvisited; padding rows are all zero and neither
        present = unvisited | (cities[..., CITY_COLUMNS["visited"]] > 0.5)
        h = self.city_embed(cities)
        for block in self.blocks:
            h = block(h, present)
        h = self.norm(h)
        w = present.unsqueeze(-1).to(h.dtype)
        graph = (h * w).sum(dim=1) / w.sum(dim=1).clamp(min=1.0)
        cur = (h * cities[..., CITY_COLUMNS["current"], None]).sum(dim=1)
        first = (h * cities[..., CITY_COLUMNS["start"], None]).sum(dim=1)
        q = self.context(th.cat([graph, cur, first], dim=-1))  # (B, E)
        e = q.shape[-1]
        nh, dh = self.n_heads, e // self.n_heads
        keys = h[:, :m] + self.cand_embed(actions.float())  # (B, M, E)
        kv_k, kv_v = self.glimpse_kv(keys).view(b, m, 2, nh, dh).unbind(2)  # (B, M, h, dh)
        s = th.einsum("bhd,bmhd->bhm", q.view(b, nh, dh), kv_k) / math.sqrt(dh)
        s = s.masked_fill(~mask[:, None, :], th.finfo(s.dtype).min)
        glimpse = self.glimpse_out(th.einsum("bhm,bmhd->bhd", _softmax(s), kv_v).reshape(b, e))  # (B, E)
        compat = th.einsum("be,bme->bm", glimpse, self.logit_key(keys)) / math.sqrt(e)
        logits = (LOGIT_CLIP * th.tanh(compat)).masked_fill(~mask, th.finfo(compat.dtype).min)
        value = self.value_head(th.cat([graph, glimpse], dim=-1)).squeeze(-1)
        return logits, th.tanh(value) if self.squash_value else value


class TSPAttentionPolicy(SetPolicy):
    """Policy and value network of R2Zero with :class:`TSPAttentionNetwork`: ``R2Zero("TSPAttentionPolicy", env)``
    on ``TSP-v0`` (its observation has ``"item_features"``, the cities).

    :param observation_space: ``Dict`` with ``"actions"`` ``(K, F)``, ``"action_mask"`` ``(K,)`` and
        ``"item_features"`` ``(K, Fi)``.
    :param action_space: ``Discrete(K)``.
    :param lr_schedule: learning-rate schedule.
    :param embed_dim: token width.
    :param n_layers: layers of the candidate embedding MLP (kept for SetPolicy's interface; the embedding is one
        layer).
    :param head_dim: hidden width of the value head.
    :param n_heads: attention heads.
    :param n_encoder_layers: self-attention blocks among the cities (Kool et al.: 3).
    :param activation_fn: activation class.
    :param optimizer_class: optimiser.
    :param optimizer_kwargs: its extra arguments.
    """

    item_key: ClassVar[str | None] = ITEM_KEY

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        *,
        embed_dim: int = 128,
        n_layers: int = 2,
        head_dim: int = 128,
        n_heads: int = 8,
        n_encoder_layers: int = 3,
        activation_fn: type[nn.Module] = nn.ReLU,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.n_heads, self.n_encoder_layers = n_heads, n_encoder_layers
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            embed_dim=embed_dim,
            n_layers=n_layers,
            head_dim=head_dim,
            activation_fn=activation_fn,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def _make_network(self, n_features: int) -> nn.Module:
        box = self.observation_space.spaces.get(ITEM_KEY) if isinstance(self.observation_space, spaces.Dict) else None
        k = self.observation_space["actions"].shape[0]
        if box is None or len(box.shape) != 2 or box.shape[0] != k:
            raise ValueError(f"TSPAttentionPolicy needs an {ITEM_KEY!r} ({k}, Fi) observation (TSP-v0's cities)")
        return TSPAttentionNetwork(
            n_features,
            int(box.shape[1]),
            embed_dim=self.embed_dim,
            n_heads=self.n_heads,
            n_encoder_layers=self.n_encoder_layers,
            head_dim=self.head_dim,
            activation_fn=self.activation_fn,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(n_heads=self.n_heads, n_encoder_layers=self.n_encoder_layers)
        return data

    def forward_candidates(
        self, actions: th.Tensor, mask: th.Tensor, items: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """:param items: ``(B, K, Fi)`` city features, required. :return: ``(logits (B, K), value (B,))``."""
        if items is None:
            raise ValueError(f"TSPAttentionPolicy reads the cities: pass obs[{ITEM_KEY!r}] as items")
        k = actions.shape[1]
        logits, value = self.net(actions, mask, items)
        if logits.shape[1] < k:
            logits = th.cat([logits, logits.new_full((logits.shape[0], k - logits.shape[1]), th.finfo(logits.dtype).min)], 1)
        return logits, value

    def evaluate_numpy(
        self, actions: np.ndarray, masks: np.ndarray, items: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Priors and values for a numpy batch (the MCTS leaf evaluator), with the torch network.

        :param items: ``(B, K, Fi)`` city features (required).
        :return: ``(priors (B, K) float64 summing to 1 over valid slots, values (B,) float64)``.
        """
        if items is None:
            raise ValueError(f"TSPAttentionPolicy reads the cities: pass obs[{ITEM_KEY!r}] as items")
        return self._evaluate_torch(actions, masks, items)

"""The roll-out policies of ``sb3-r2 solve --method r2 --rollout NAME``, built for a bin-packing instance set, and the
portfolio of several.

Every roll-out is a :class:`~sb3_r2.baselines.rollout_base.CompletionRollout`; :func:`make_rollout` builds one by name
for the instances' dimension and support rule, and the caller hands it to the search
(``R2Zero.solve(..., rollout_mix=lam, rollout=make_rollout(name, dim, support=...))``). The names are
:data:`sb3_r2.baselines.ROLLOUTS`:

* ``ep``: the extreme-point greedy (:mod:`sb3_r2.baselines.ep_rollout`), 2D and 3D;
* ``ep-contact``: the same moves, a contact-area merit among the cheapest (:mod:`sb3_r2.baselines.contact_rollout`);
* ``guillotine``: Jylanki's guillotine packer, best area fit and minimise-area split, 2D only
  (:mod:`sb3_r2.baselines.guillotine_rollout`); ``guillotine-bssf``: best short side fit, shorter-leftover-axis split;
* ``portfolio``: every member of :data:`PORTFOLIO` for the dimension on each leaf, the best completion taken
  (:class:`PortfolioRollout`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from sb3_r2.baselines.contact_rollout import ContactRollout
from sb3_r2.baselines.ep_rollout import EpRollout
from sb3_r2.baselines.guillotine_rollout import GuillotineRollout
from sb3_r2.baselines.rollout_base import CompletionRollout
from sb3_r2.envs.geometry import bin_cost

__all__ = ["PORTFOLIO", "ROLLOUT_FACTORIES", "PortfolioRollout", "make_rollout"]


class PortfolioRollout(CompletionRollout):
    """Several roll-outs per leaf, the completion of least bin cost (highest ``C*/C``) taken, the first member's on
    ties. It costs the sum of its members' roll-outs, and its completion is never worse than any member's.

    :param members: the roll-outs, all of one dimension and support rule.
    :raises ValueError: no member, or members of different dimensions or support rules.
    """

    name = "portfolio"

    def __init__(self, members: Sequence[CompletionRollout]) -> None:
        members = list(members)
        if not members:
            raise ValueError("a roll-out portfolio needs at least one member")
        if len({(m.dim, m.support) for m in members}) != 1:
            raise ValueError("the members of a roll-out portfolio must share their dimension and support rule")
        super().__init__(members[0].dim, support=members[0].support)
        self.members = members

    def complete(self, items: np.ndarray, pos: np.ndarray, size: np.ndarray, placed: np.ndarray):
        best = None
        for m in self.members:
            p, s = m.complete(items, pos, size, placed)
            cost = float(bin_cost((p + s).max(axis=0)))
            if best is None or cost < best[0]:
                best = (cost, p, s)
        return best[1], best[2]


#: the members of ``portfolio`` by dimension
PORTFOLIO: dict[int, tuple[str, ...]] = {2: ("ep", "guillotine", "ep-contact"), 3: ("ep", "ep-contact")}


def _guillotine_bssf(dim: int, *, support: bool = True) -> GuillotineRollout:
    return GuillotineRollout(dim, support=support, fit="bssf", split="slas")


def _portfolio(dim: int, *, support: bool = True) -> PortfolioRollout:
    return PortfolioRollout([ROLLOUT_FACTORIES[name](dim, support=support) for name in PORTFOLIO[2 if dim == 2 else 3]])


#: roll-out constructors by name: ``factory(dim, support=...)``; the names are :data:`sb3_r2.baselines.ROLLOUTS`
ROLLOUT_FACTORIES: dict[str, Callable[..., CompletionRollout]] = {
    "ep": EpRollout,
    "ep-contact": ContactRollout,
    "guillotine": GuillotineRollout,
    "guillotine-bssf": _guillotine_bssf,
    "portfolio": _portfolio,
}


def make_rollout(name: str, dim: int, *, support: bool = True) -> CompletionRollout:
    """The roll-out policy ``name`` for instances of dimension ``dim`` under the support rule ``support``.

    :raises ValueError: an unknown name, or a dimension the policy does not pack (``guillotine`` is 2D only).
    """
    if name not in ROLLOUT_FACTORIES:
        raise ValueError(f"unknown roll-out policy {name!r}; choose from {', '.join(sorted(ROLLOUT_FACTORIES))}")
    if dim not in (2, 3):
        raise ValueError(f"roll-outs pack 2D or 3D instances, not {dim}D")
    return ROLLOUT_FACTORIES[name](dim, support=support)

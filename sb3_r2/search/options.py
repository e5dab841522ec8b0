"""The settings of the search guided by an R2Zero network at inference (``sb3-r2 solve --method r2``,
:meth:`R2Zero.solve <sb3_r2.r2zero.solving.R2ZeroSolving.solve>`), and the one function that decides their defaults.

:func:`resolve_search_options` turns the settings given (``None``: not given) into an :class:`R2SearchOptions` for a
problem and dimension; the classical methods' options (:class:`~sb3_r2.baselines.SolveOptions`) are apart. The
defaults, and where they were measured (docs/search_levers.md, docs/results.md, docs/tsp.md):

* bin packing: roll-outs mixed into the leaf values at :data:`R2_DEFAULT_ROLLOUT_MIX` (AlphaGo's
  ``(1 - lambda) v + lambda z``, Silver et al. 2016), with the roll-out :data:`R2_DEFAULT_ROLLOUT` of the dimension
  and :data:`MIXED_DEFAULT_SIMULATIONS` of it; without roll-outs, :data:`PAPER_SIMULATIONS` (the R2 paper's sec. 5)
  for PUCT and :data:`GUMBEL_DEFAULT_SIMULATIONS` for Gumbel AlphaZero;
* bin packing in 3D, with roll-outs mixed in: the answer polished by :data:`R2_DEFAULT_POLISH_ITERS` rounds of ruin
  and recreate (:mod:`sb3_r2.baselines.polish`) at :data:`POLISHED_DEFAULT_SIMULATIONS`;
* TSP: :data:`R2_TSP_SEARCH` at :data:`R2_TSP_SIMULATIONS` and :data:`R2_TSP_ROLLOUT_MIX`;
* both: the incumbent answer on (Schadd et al. 2008); the search kind and Gumbel's ``m`` the model's own.

The default simulations follow the search *given*: with none given, the model's own search runs at PUCT's count
(every shipped model searches with PUCT).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = [
    "GUMBEL_DEFAULT_SIMULATIONS",
    "MIXED_DEFAULT_SIMULATIONS",
    "PAPER_SIMULATIONS",
    "R2_DEFAULT_ROLLOUT",
    "POLISHED_DEFAULT_SIMULATIONS",
    "R2_DEFAULT_POLISH_ITERS",
    "R2_DEFAULT_ROLLOUT_MIX",
    "R2_TSP_ROLLOUT_MIX",
    "R2_TSP_SEARCH",
    "R2_TSP_SIMULATIONS",
    "ROLLOUTS",
    "ROLLOUTS_2D",
    "R2SearchOptions",
    "check_rollout",
    "default_simulations",
    "resolve_search_options",
]

#: simulations per move of the Gumbel search without roll-outs when none are given (PUCT's stay
#: :data:`PAPER_SIMULATIONS`); measured with the shipped models in docs/search.md
GUMBEL_DEFAULT_SIMULATIONS = 64
#: simulations per move otherwise (the paper's sec. 5 setting)
PAPER_SIMULATIONS = 300
#: ``lambda`` of the bin-packing leaf values when none is given: greedy roll-outs mixed into the network's value
#: (docs/search_levers.md, docs/results.md "Side 30")
R2_DEFAULT_ROLLOUT_MIX = 0.5
#: the bin-packing roll-out policies by name (:func:`sb3_r2.baselines.rollouts.make_rollout` builds them)
ROLLOUTS = ("ep", "ep-contact", "guillotine", "guillotine-bssf", "portfolio")
#: the roll-outs that pack 2D instances only
ROLLOUTS_2D = ("guillotine", "guillotine-bssf")
#: the bin-packing roll-out by dimension when none is given: the guillotine packer in 2D, the extreme-point greedy in
#: 3D (the best of each dimension within the 3D time budget on a validation set; docs/search_levers.md, "Roll-out
#: policies")
R2_DEFAULT_ROLLOUT = {2: "guillotine", 3: "ep"}
#: simulations per move of a bin-packing search that mixes roll-outs, by dimension, when none are given
#: (docs/results.md: the 3D count keeps a 50-item side-30 instance within its time budget on one core)
MIXED_DEFAULT_SIMULATIONS = {2: 128, 3: 64}
#: rounds of incumbent polishing (ruin and recreate, :mod:`sb3_r2.baselines.polish`) of a bin-packing search that
#: mixes roll-outs, by dimension, when none are given: on in 3D (the validation set of docs/search_levers.md,
#: "Incumbent polishing", then the 100-instance side-30 test cells of docs/results.md); not measured in 2D
R2_DEFAULT_POLISH_ITERS = {2: 0, 3: 1000}
#: simulations per move of a 3D search that mixes roll-outs and polishes its answer, when none are given: fewer than
#: :data:`MIXED_DEFAULT_SIMULATIONS`, so the polish fits in the same time
POLISHED_DEFAULT_SIMULATIONS = {3: 56}
#: simulations per move of the TSP search (the multi-start search of :mod:`sb3_r2.baselines.tsp.multi_start`)
R2_TSP_SIMULATIONS = 8
#: ``lambda`` of the TSP leaf values
R2_TSP_ROLLOUT_MIX = 0.0
#: the TSP tree search
R2_TSP_SEARCH = "gumbel"


@dataclass(frozen=True)
class R2SearchOptions:
    """The settings of one solve with the network-guided search, every default decided
    (:func:`resolve_search_options`).

    :param n_simulations: simulations per move.
    :param search: ``"puct"`` or ``"gumbel"``; ``None``: the model's own.
    :param max_considered_actions: Gumbel's root actions ``m``; ``None``: the model's own.
    :param incumbent: answer with the best complete solution the search reached anywhere when it beats the played
        path (Schadd et al. 2008).
    :param rollout_mix: ``lambda`` of the leaf values ``(1 - lambda) v_net + lambda z_rollout``; ``0``: the network
        alone.
    :param rollout: the name of the roll-out policy mixed in (bin packing: one of :data:`ROLLOUTS`); ``None`` without
        roll-outs, or where the problem has one roll-out only (the TSP).
    :param polish_iters: bin packing: rounds of ruin and recreate on the answer (incumbent polishing,
        :mod:`sb3_r2.baselines.polish`; ``R2Zero.solve`` then needs the polish object, ``polish=``); ``0``: off, the
        default.
    """

    n_simulations: int
    search: str | None = None
    max_considered_actions: int | None = None
    incumbent: bool = True
    rollout_mix: float = 0.0
    rollout: str | None = None
    polish_iters: int = 0


def resolve_search_options(
    problem: str,
    dim: int | None = None,
    *,
    n_simulations: int | None = None,
    search: str | None = None,
    max_considered_actions: int | None = None,
    incumbent: bool | None = None,
    rollout_mix: float | None = None,
    rollout: str | None = None,
    polish_iters: int | None = None,
) -> R2SearchOptions:
    """The :class:`R2SearchOptions` of a solve of ``problem`` instances of dimension ``dim``: the settings given
    (``None``: not given) are kept, every other one takes its default (see the module's docstring).

    :param problem: ``"binpack"`` or ``"tsp"``.
    :param dim: bin packing: 2 or 3 (the roll-out and the simulations with roll-outs depend on it).
    :param polish_iters: rounds of incumbent polishing (``None``: :data:`R2_DEFAULT_POLISH_ITERS` of the dimension
        with roll-outs mixed in on bin packing, else ``0``, off).
    :raises ValueError: bin packing: an unknown ``rollout``, or a 2D-only one for 3D instances; a negative
        ``polish_iters``, or one above 0 on the TSP.
    """
    if polish_iters is not None and (isinstance(polish_iters, bool) or not isinstance(polish_iters, int) or polish_iters < 0):
        raise ValueError(f"polish_iters must be an integer >= 0, got {polish_iters!r}")
    if polish_iters and problem != "binpack":
        raise ValueError("incumbent polishing packs bins: polish_iters applies to bin packing only")
    if problem == "tsp":
        polish_iters = 0
        search = R2_TSP_SEARCH if search is None else search
        rollout_mix = R2_TSP_ROLLOUT_MIX if rollout_mix is None else rollout_mix
        n_simulations = R2_TSP_SIMULATIONS if n_simulations is None else n_simulations
    else:
        check_rollout(rollout, dim)
        d = 2 if dim == 2 else 3
        rollout_mix = R2_DEFAULT_ROLLOUT_MIX if rollout_mix is None and problem == "binpack" else rollout_mix or 0.0
        if rollout_mix and rollout is None and problem == "binpack":
            rollout = R2_DEFAULT_ROLLOUT[d]
        if polish_iters is None:
            polish_iters = R2_DEFAULT_POLISH_ITERS[d] if rollout_mix and problem == "binpack" else 0
        if n_simulations is None:
            if polish_iters and rollout_mix and d in POLISHED_DEFAULT_SIMULATIONS:
                n_simulations = POLISHED_DEFAULT_SIMULATIONS[d]
            else:
                n_simulations = default_simulations(d, search=search, rollout_mix=rollout_mix)
    return R2SearchOptions(
        n_simulations=n_simulations,
        search=search,
        max_considered_actions=max_considered_actions,
        incumbent=incumbent is not False,
        rollout_mix=rollout_mix,
        rollout=rollout,
        polish_iters=polish_iters,
    )


def check_rollout(rollout: str | None, dim: int | None) -> None:
    """Refuse a bin-packing roll-out name that is unknown, or 2D-only for instances of another dimension.

    :raises ValueError: one line naming it.
    """
    if rollout is not None and (rollout not in ROLLOUTS or (rollout in ROLLOUTS_2D and dim != 2)):
        what = "packs 2D instances only" if rollout in ROLLOUTS else f"is unknown; choose from {', '.join(ROLLOUTS)}"
        raise ValueError(f"the roll-out policy {rollout!r} {what}")


def default_simulations(dim: int, *, search: str | None = None, rollout_mix: float | None = None) -> int:
    """Simulations per move of a bin-packing tree search when none are given: :data:`MIXED_DEFAULT_SIMULATIONS` of
    ``dim`` with roll-outs mixed in, else those of the search given (:data:`GUMBEL_DEFAULT_SIMULATIONS` for Gumbel,
    :data:`PAPER_SIMULATIONS` for PUCT or the model's own); plain MCTS takes them too."""
    if rollout_mix:
        return MIXED_DEFAULT_SIMULATIONS[2 if dim == 2 else 3]
    return _UNMIXED_SIMULATIONS.get(search, PAPER_SIMULATIONS)


#: the default simulations without roll-outs of a search given by name (any other: :data:`PAPER_SIMULATIONS`)
_UNMIXED_SIMULATIONS: dict[Any, int] = {"gumbel": GUMBEL_DEFAULT_SIMULATIONS}

"""Solution methods behind ``sb3-r2 solve --method NAME``, keyed by problem family.

Every bin-packing method is a function ``solve(items, dim, opts) -> SolveResult`` registered by name in
:data:`METHODS` as ``"module:function"``; every TSP method a function ``solve(coords, opts) -> TSPResult`` in
:data:`~sb3_r2.baselines.tsp.TSP_METHODS`. :data:`PROBLEM_METHODS` maps each problem to its registry. Methods are
imported on first use, so a method whose optional dependency is missing fails with a clear message only when it
is asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from sb3_r2.baselines.tsp import TSP_METHODS
from sb3_r2.common.episodes import play
from sb3_r2.envs.geometry import packing_utilisation
from sb3_r2.search.options import (
    GUMBEL_DEFAULT_SIMULATIONS,
    MIXED_DEFAULT_SIMULATIONS,
    PAPER_SIMULATIONS,
    R2_DEFAULT_ROLLOUT,
    R2_DEFAULT_ROLLOUT_MIX,
    ROLLOUTS,
    ROLLOUTS_2D,
    R2SearchOptions,
    check_rollout,
    default_simulations,
    resolve_search_options,
)

__all__ = [
    "BATCH_METHODS",
    "GUMBEL_DEFAULT_SIMULATIONS",
    "METHODS",
    "MIXED_DEFAULT_SIMULATIONS",
    "PAPER_SIMULATIONS",
    "PROBLEM_METHODS",
    "MissingDependencyError",
    "SolveOptions",
    "R2_DEFAULT_ROLLOUT",
    "R2_DEFAULT_ROLLOUT_MIX",
    "ROLLOUTS",
    "ROLLOUTS_2D",
    "ResolvedOptions",
    "SolveResult",
    "get_method",
    "method_defaults",
    "search_options",
    "play",
    "score",
    "utilisation",
]

@dataclass
class SolveOptions:
    """Options shared by all methods; each method reads the ones it understands.

    :param time_limit: seconds per instance (solvers, portfolios), ``None`` for the method's default.
    :param workers: CPU workers (CP-SAT), ``None`` for all cores of this machine.
    :param seed: random seed (random play, MCTS roll-outs, multi-start orders).
    :param simulations: MCTS simulations per move (``mcts``, ``r2``); ``None``: the method's default
        (:func:`method_defaults`; ``r2``: :func:`sb3_r2.search.options.resolve_search_options`).
    :param model: path of an R2Zero model (``r2``, ``r2-net``, ``r2-cpsat``); ``None``: the nearest shipped one.
    :param starts: number of starts of multi-start heuristics (``ep``).
    :param beam: beam width (``ep``).
    :param support: enforce centre-of-gravity support.
    :param trust_pickle: let a ``model`` file that needs unpickling load (unpickling can run code).
    :param search: the tree search of ``r2``, ``"puct"`` or ``"gumbel"``; ``None`` for the model's own.
    :param max_considered_actions: Gumbel's root actions ``m`` (``r2``); ``None`` for the model's setting.
    :param incumbent: ``r2`` answers with the best complete packing its search reached anywhere (Schadd et al.
        2008) when it beats the played path; ``None``: on, the default (docs/search_levers.md); ``False``: the
        played path.
    :param rollout_mix: ``lambda`` of ``r2``'s leaf values ``(1 - lambda) v_net + lambda z_rollout`` (Silver et al.
        2016); ``None``: :data:`~sb3_r2.search.options.R2_DEFAULT_ROLLOUT_MIX` on bin packing, ``0`` (the network
        alone) elsewhere.
    :param rollout: ``r2``'s roll-out policy when it mixes roll-outs, one of :data:`~sb3_r2.search.options.ROLLOUTS`;
        ``None``: :data:`~sb3_r2.search.options.R2_DEFAULT_ROLLOUT` of the dimension.
    :param polish_iters: ``r2`` on bin packing polishes its answer by this many rounds of ruin and recreate
        (:mod:`sb3_r2.baselines.polish`, seeded by ``seed``); ``None``: the default of
        :func:`~sb3_r2.search.options.resolve_search_options` (1000 in 3D with roll-outs mixed in, else 0, off).
    :param trees: ``r2`` solves this many instances of a file together in lockstep (one network call per
        simulation wave for all); the same packings, ``seconds`` is then the batch's time per instance; ``None``: 1.
    :param extra: method-specific options.
    """

    time_limit: float | None = None
    workers: int | None = None
    seed: int = 0
    simulations: int | None = None
    model: str | None = None
    starts: int = 1
    beam: int = 1
    support: bool = True
    trust_pickle: bool = False
    search: str | None = None
    max_considered_actions: int | None = None
    incumbent: bool | None = None
    rollout_mix: float | None = None
    rollout: str | None = None
    polish_iters: int | None = None
    trees: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class SolveResult:
    """A complete packing: ``positions`` and rotated ``sizes`` of shape ``(N, dim)``, row ``i`` for item ``i``.

    ``extra`` goes into the solutions file next to the reward (e.g. ``{"optimal": True}``).
    """

    positions: np.ndarray
    sizes: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)


class ResolvedOptions(SolveOptions):
    """:class:`SolveOptions` whose defaults :func:`method_defaults` filled in for the method of a solve: the method
    and the solutions file's header then read the same values, decided once."""


#: methods whose search mixes roll-outs by default on bin packing (``r2-cpsat`` runs ``r2`` first)
_MIXED_BY_DEFAULT = ("r2", "r2-cpsat")


def method_defaults(method: str, opts: SolveOptions, problem: str = "binpack", dim: int = 3) -> SolveOptions:
    """``opts`` with the settings left ``None`` that ``method`` reads filled in, as a :class:`ResolvedOptions`, so a
    solutions file's header and the method see the same values. ``r2`` (and ``r2-cpsat``) take theirs from
    :func:`sb3_r2.search.options.resolve_search_options` (``rollout_mix``, ``rollout``, ``simulations``; on the TSP also
    ``search`` and the multi-start's ``extra`` settings), other methods ``simulations`` from
    :func:`~sb3_r2.search.options.default_simulations`. Settings already given are kept; options already resolved are
    returned as they are.

    :param dim: the instances' dimension (bin packing: 2 or 3).
    :raises ValueError: an unknown ``rollout``, or a 2D-only one for 3D instances.
    """
    if isinstance(opts, ResolvedOptions):
        return opts
    changes: dict[str, Any] = {}
    if method == "r2" and problem == "tsp":
        changes = _tsp_r2_defaults(opts)
    elif method in _MIXED_BY_DEFAULT and problem == "binpack":
        r2 = search_options(opts, problem, dim)
        given = {
            "rollout_mix": opts.rollout_mix,
            "rollout": opts.rollout,
            "simulations": opts.simulations,
            "polish_iters": opts.polish_iters,
        }
        resolved = {
            "rollout_mix": r2.rollout_mix,
            "rollout": r2.rollout,
            "simulations": r2.n_simulations,
            "polish_iters": r2.polish_iters,
        }
        changes = {k: v for k, v in resolved.items() if given[k] is None and v is not None}
    else:
        check_rollout(opts.rollout, dim)
        if opts.simulations is None:
            changes["simulations"] = default_simulations(dim, search=opts.search, rollout_mix=opts.rollout_mix)
    return ResolvedOptions(**{**{f.name: getattr(opts, f.name) for f in fields(SolveOptions)}, **changes})


def search_options(opts: SolveOptions, problem: str = "binpack", dim: int = 3) -> R2SearchOptions:
    """The :class:`~sb3_r2.search.options.R2SearchOptions` of ``r2`` with ``opts``: the settings ``opts`` gives, the
    others :func:`~sb3_r2.search.options.resolve_search_options`'s defaults."""
    return resolve_search_options(
        problem,
        dim,
        n_simulations=opts.simulations,
        search=opts.search,
        max_considered_actions=opts.max_considered_actions,
        incumbent=opts.incumbent,
        rollout_mix=opts.rollout_mix,
        rollout=opts.rollout,
        polish_iters=opts.polish_iters if problem == "binpack" else None,
    )


def _tsp_r2_defaults(opts: SolveOptions) -> dict[str, Any]:
    """The unset settings of ``r2`` on the TSP: the search's (:func:`search_options`) and the multi-start's
    (:mod:`sb3_r2.baselines.tsp.multi_start`, ``R2_TSP_STARTS`` and ``R2_TSP_TRANSFORMS``)."""
    from sb3_r2.baselines import tsp

    r2 = search_options(opts, "tsp")
    changes: dict[str, Any] = {}
    if opts.search is None:
        changes["search"] = r2.search
    if opts.rollout_mix is None:
        changes["rollout_mix"] = r2.rollout_mix
    if opts.simulations is None:
        changes["simulations"] = r2.n_simulations
    extra = dict(opts.extra)
    extra.setdefault("tsp_starts", tsp.R2_TSP_STARTS)
    extra.setdefault("tsp_transforms", tsp.R2_TSP_TRANSFORMS)
    if extra != opts.extra:
        changes["extra"] = extra
    return changes


def score(solution: Any) -> float:
    """The paper's scoring of a solution (a :class:`~sb3_r2.envs.instances.Solution`): a solver that found
    no feasible packing in time (``extra["feasible"] is False``, its fallback packing) gets 0."""
    return 0.0 if solution.extra.get("feasible", True) is False else float(solution.reward)


def utilisation(solution: Any) -> float:
    """Volume utilisation of a solution, recomputed from its placements
    (:func:`~sb3_r2.envs.geometry.packing_utilisation`); 0, as in :func:`score`, for a solver's fallback packing
    (``extra["feasible"] is False``)."""
    if solution.extra.get("feasible", True) is False:
        return 0.0
    return packing_utilisation(solution.positions, solution.sizes)


class MissingDependencyError(ImportError):
    """A method needs an optional dependency that is not installed."""


METHODS: dict[str, str] = {
    "lego": "sb3_r2.baselines.lego:solve",
    "random": "sb3_r2.baselines.random_play:solve",
    "cpsat": "sb3_r2.baselines.cpsat:solve",
    "rectpack": "sb3_r2.baselines.rectpack_portfolio:solve",
    "ep": "sb3_r2.baselines.extreme_points:solve",
    "ep-cpsat": "sb3_r2.baselines.extreme_points:solve_ep_cpsat",
    "ep-time": "sb3_r2.baselines.ep_timed:solve",
    "mcts": "sb3_r2.baselines.search_methods:solve_mcts",
    "r2": "sb3_r2.baselines.search_methods:solve_r2",
    "r2-net": "sb3_r2.baselines.search_methods:solve_r2_net",
    "r2-cpsat": "sb3_r2.baselines.r2_cpsat:solve",
    "supervised": "sb3_r2.baselines.supervised:solve",
}


#: the bin-packing methods that also solve many instances together, in lockstep (``SolveOptions.trees`` of them):
#: ``solve_batch(items_list, dim, opts) -> list[SolveResult]``, the same packings as one at a time
BATCH_METHODS: dict[str, str] = {"r2": "sb3_r2.baselines.search_methods:solve_r2_batch"}

#: problem family -> its method registry
PROBLEM_METHODS: dict[str, dict[str, str]] = {"binpack": METHODS, "tsp": TSP_METHODS}


def get_method(name: str, problem: str = "binpack", *, batch: bool = False) -> Callable[..., Any]:
    """The solve function registered as ``name`` for ``problem`` (``"binpack"``: ``solve(items, dim, opts)``,
    ``"tsp"``: ``solve(coords, opts)``).

    :param batch: the method's lockstep function of :data:`BATCH_METHODS` instead (bin packing).
    :raises ValueError: unknown problem or method, or a method without a lockstep function.
    :raises MissingDependencyError: its optional dependency is missing.
    """
    if problem not in PROBLEM_METHODS:
        raise ValueError(f"unknown problem {problem!r}; choose from {', '.join(PROBLEM_METHODS)}")
    methods = PROBLEM_METHODS[problem]
    if name not in methods:
        raise ValueError(f"unknown {problem} method {name!r}; choose from {', '.join(sorted(methods))}")
    if batch and (problem != "binpack" or name not in BATCH_METHODS):
        raise ValueError(f"the {problem} method {name!r} solves one instance at a time")
    module, func = (BATCH_METHODS if batch else methods)[name].split(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and not e.name.startswith("sb3_r2"):
            raise MissingDependencyError(
                f"method {name!r} needs the package {e.name!r}: pip install 'sb3-r2[solvers]'"
            ) from None
        raise
    return getattr(mod, func)

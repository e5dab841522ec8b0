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
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sb3_r2.baselines.tsp import TSP_METHODS
from sb3_r2.common.episodes import play
from sb3_r2.envs.geometry import packing_utilisation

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
    "SolveResult",
    "get_method",
    "method_defaults",
    "play",
    "score",
    "utilisation",
]

#: simulations per move of ``sb3-r2 solve --search gumbel`` when ``--simulations`` is not given (PUCT's stay 300).
#: From ``benchmarks/search_inference.py`` (docs/search.md): with the shipped models Gumbel lost 0.01 to 0.03 mean
#: reward to PUCT at 4 to 32 simulations and came within 0.003 (2D) or above PUCT-64 (3D) only at 64.
GUMBEL_DEFAULT_SIMULATIONS = 64
#: simulations per move of MCTS methods otherwise (the paper's sec. 5 setting)
PAPER_SIMULATIONS = 300
#: ``lambda`` of ``--method r2``'s leaf values on bin packing when ``--rollout-mix`` is not given: greedy roll-outs
#: mixed into the network's value, with the incumbent (docs/search_levers.md). On 100 side-30 instances per cell it
#: beat the paper's PUCT-300 without roll-outs in reward and time (docs/results.md, "Side 30").
R2_DEFAULT_ROLLOUT_MIX = 0.5
#: the roll-out policies of ``--method r2 --rollout NAME`` (:mod:`sb3_r2.baselines.rollouts` builds them)
ROLLOUTS = ("ep", "ep-contact", "guillotine", "guillotine-bssf", "portfolio")
#: the roll-outs that pack 2D instances only
ROLLOUTS_2D = ("guillotine", "guillotine-bssf")
#: the roll-out policy of ``--method r2`` by dimension when ``--rollout`` is not given: the best of each dimension's
#: roll-outs on a side-30 validation set (seed 1) apart from the benchmark's test sets (docs/search_levers.md,
#: "Roll-out policies"): in 2D the guillotine packer; in 3D the extreme-point greedy, since ep-contact (a little
#: better) takes 10.7 s per 50-item instance on one core, past the 10 s the 3D default is held to
R2_DEFAULT_ROLLOUT = {2: "guillotine", 3: "ep"}
#: simulations per move of a search that mixes roll-outs, by dimension, when ``--simulations`` is not given. 3D: 64,
#: which keeps a 50-item side-30 instance within 10 s on one core. 2D: 128, whose roll-outs cost a fifth of 3D's: at 64
#: it ended 3 of 30 side-30 2D-30 instances one unit above the rectpack portfolio (0.9831 against 0.9836), at 128 it was
#: level (0.9836, 1 win and 1 loss), on a validation set (seed 1) apart from the benchmark's (docs/results.md)
MIXED_DEFAULT_SIMULATIONS = {2: 128, 3: 64}


@dataclass
class SolveOptions:
    """Options shared by all methods; each method reads the ones it understands.

    :param time_limit: seconds per instance (solvers, portfolios), ``None`` for the method's default.
    :param workers: CPU workers (CP-SAT), ``None`` for all cores of this machine.
    :param seed: random seed (random play, MCTS roll-outs, multi-start orders).
    :param simulations: MCTS simulations per move (``mcts``, ``r2``); ``None``: the method's default
        (:func:`method_defaults`).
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
        2016); ``None``: :data:`R2_DEFAULT_ROLLOUT_MIX` on bin packing, ``0`` (the network alone) elsewhere.
    :param rollout: ``r2``'s roll-out policy when it mixes roll-outs, one of :data:`ROLLOUTS`; ``None``:
        :data:`R2_DEFAULT_ROLLOUT` of the dimension.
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


#: methods whose search mixes roll-outs by default on bin packing (``r2-cpsat`` runs ``r2`` first)
_MIXED_BY_DEFAULT = ("r2", "r2-cpsat")


def method_defaults(method: str, opts: SolveOptions, problem: str = "binpack", dim: int = 3) -> SolveOptions:
    """``opts`` with the settings left ``None`` that ``method`` reads filled in, so a solutions file's header and
    the method see the same values: ``rollout_mix`` (:data:`R2_DEFAULT_ROLLOUT_MIX` for ``r2`` on bin packing, else
    ``0``), ``rollout`` (:data:`R2_DEFAULT_ROLLOUT` of ``dim`` when roll-outs are mixed in) and ``simulations``
    (:data:`MIXED_DEFAULT_SIMULATIONS` of ``dim`` with roll-outs, :data:`GUMBEL_DEFAULT_SIMULATIONS` with
    ``search="gumbel"``, else :data:`PAPER_SIMULATIONS`). Settings already given are kept;
    so is ``opts`` itself when nothing is missing.

    :param dim: the instances' dimension (bin packing: 2 or 3).
    :raises ValueError: an unknown ``rollout``, or a 2D-only one for 3D instances.
    """
    changes: dict[str, Any] = {}
    if method == "r2" and problem == "tsp":
        return _tsp_r2_defaults(opts)
    mix = opts.rollout_mix
    if mix is None and method in _MIXED_BY_DEFAULT and problem == "binpack":
        mix = changes["rollout_mix"] = R2_DEFAULT_ROLLOUT_MIX
    if opts.rollout is not None and (opts.rollout not in ROLLOUTS or (opts.rollout in ROLLOUTS_2D and dim != 2)):
        what = "packs 2D instances only" if opts.rollout in ROLLOUTS else f"is unknown; choose from {', '.join(ROLLOUTS)}"
        raise ValueError(f"the roll-out policy {opts.rollout!r} {what}")
    if mix and opts.rollout is None and problem == "binpack":
        changes["rollout"] = R2_DEFAULT_ROLLOUT[2 if dim == 2 else 3]
    if opts.simulations is None:
        if mix:
            changes["simulations"] = MIXED_DEFAULT_SIMULATIONS[2 if dim == 2 else 3]
        elif opts.search == "gumbel":
            changes["simulations"] = GUMBEL_DEFAULT_SIMULATIONS
        else:
            changes["simulations"] = PAPER_SIMULATIONS
    return replace(opts, **changes) if changes else opts


def _tsp_r2_defaults(opts: SolveOptions) -> SolveOptions:
    """``opts`` with the unset settings of ``r2`` on the TSP at :mod:`sb3_r2.baselines.tsp`'s ``R2_TSP_*`` defaults
    (the multi-start search of :mod:`sb3_r2.baselines.tsp.multi_start`)."""
    from sb3_r2.baselines import tsp

    changes: dict[str, Any] = {}
    if opts.search is None:
        changes["search"] = tsp.R2_TSP_SEARCH
    if opts.rollout_mix is None:
        changes["rollout_mix"] = tsp.R2_TSP_ROLLOUT_MIX
    if opts.simulations is None:
        changes["simulations"] = tsp.R2_TSP_SIMULATIONS
    extra = dict(opts.extra)
    extra.setdefault("tsp_starts", tsp.R2_TSP_STARTS)
    extra.setdefault("tsp_transforms", tsp.R2_TSP_TRANSFORMS)
    if extra != opts.extra:
        changes["extra"] = extra
    return replace(opts, **changes) if changes else opts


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

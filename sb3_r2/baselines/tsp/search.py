"""TSP methods built on the tree search: ``r2`` (search guided by an R2Zero network), ``r2-net`` (the network
alone, greedy) and ``mcts`` (plain MCTS with random roll-outs, appendix B of the R2 paper).

``--model PATH`` selects the network; by default the shipped TSP model trained on the nearest city count
(:func:`sb3_r2.r2zero.inference.default_tsp_model_path`).
"""

from __future__ import annotations

import numpy as np

from sb3_r2.baselines import SolveOptions, method_defaults
from sb3_r2.baselines.search_methods import play_plain_mcts
from sb3_r2.baselines.tsp import TSPResult
from sb3_r2.common.random_state import torch_threads
from sb3_r2.envs.tsp import TSPEnv

__all__ = ["PLAIN_MCTS_C_PUCT", "solve_mcts", "solve_r2", "solve_r2_net"]

#: PUCT constant of plain MCTS (values: minus the length over the nearest-neighbour length, about -1); of 0.1, 0.3
#: and 1 at 200 simulations on three 20-city instances, 1 gave the shortest tours
PLAIN_MCTS_C_PUCT = 1.0


def _model(coords: np.ndarray, opts: SolveOptions):
    from sb3_r2.r2zero.inference import load_model

    return load_model(opts.model, problem="tsp", n_cities=len(coords), trust_pickle=opts.trust_pickle)


def solve_r2(coords: np.ndarray, opts: SolveOptions) -> TSPResult:
    """The search guided by the network (:func:`~sb3_r2.baselines.tsp.multi_start.search_tour`): ``opts.simulations``
    per move on ``extra["tsp_starts"]`` start cities times ``extra["tsp_transforms"]`` symmetries, roll-outs mixed
    with ``opts.rollout_mix``, the best 2-opt-polished incumbent kept; unset settings take the ``R2_TSP_*`` defaults
    of :mod:`sb3_r2.baselines.tsp`. ``opts.incumbent=False``: the played path of one tree, as the model plays it
    (``R2Zero.solve``), without roll-outs, variants or 2-opt.
    """
    from sb3_r2.baselines.tsp.multi_start import search_tour

    opts = method_defaults("r2", opts, "tsp")
    model = _model(coords, opts)
    if opts.incumbent is False:
        with torch_threads(1):
            res = model.solve(
                np.asarray(coords),
                n_simulations=opts.simulations,
                search=opts.search,
                max_considered_actions=opts.max_considered_actions,
            )
        return TSPResult(np.asarray(res["tour"], np.int64), extra={"simulations": opts.simulations, "search": opts.search})
    with torch_threads(1):
        found = search_tour(
            model,
            np.asarray(coords),
            n_simulations=opts.simulations,
            n_starts=int(opts.extra["tsp_starts"]),
            n_transforms=int(opts.extra["tsp_transforms"]),
            search=opts.search,
            max_considered_actions=opts.max_considered_actions,
            rollout_mix=opts.rollout_mix,
        )
    return TSPResult(found.tour, extra={"source": found.source, "played_length": found.played[0]})


def solve_r2_net(coords: np.ndarray, opts: SolveOptions) -> TSPResult:
    """The network alone: masked argmax of the policy at every move."""
    from sb3_r2.r2zero.inference import greedy_tour

    model = _model(coords, opts)
    with torch_threads(1):
        tour, _ = greedy_tour(model, np.asarray(coords))
    return TSPResult(tour)


def solve_mcts(coords: np.ndarray, opts: SolveOptions) -> TSPResult:
    """Plain MCTS: ``opts.simulations`` per move, uniform priors, one random roll-out per simulation, values the
    raw return of ``TSPEnv(reward="nn_ratio")`` (minus the length over the nearest-neighbour tour's)."""
    opts = method_defaults("mcts", opts, "tsp")
    env = TSPEnv(n_cities=len(coords), reward="nn_ratio")
    env.reset(options={"coords": coords})
    game = play_plain_mcts(env, TSPEnv(n_cities=len(coords), reward="nn_ratio"), opts, PLAIN_MCTS_C_PUCT)
    return TSPResult(np.asarray(game.info["tour"], np.int64), extra={"simulations": opts.simulations})

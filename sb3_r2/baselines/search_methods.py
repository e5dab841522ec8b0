"""``sb3-r2 solve`` methods built on the tree search: ``r2``, ``r2-net`` and the plain ``mcts`` baseline.

* ``r2``: tree search guided by an R2Zero network (``--simulations`` per move; ``--search puct``: the most visited
  move, ``--search gumbel``: Gumbel AlphaZero's sequential halving; default: the model's search).
* ``r2-net``: the network alone, masked argmax at every move (appendix C's "network without MCTS").
* ``mcts``: plain MCTS of appendix B, same tree code, uniform priors and one random roll-out per
  simulation, values = raw MDP return (no network, no ranking).

``--model PATH`` selects the network; by default the shipped model nearest to the instance (dimension, then items,
then side: :func:`sb3_r2.r2zero.inference.default_model_path`; a solved file picks one for all its instances,
:func:`sb3_r2.baselines.runner.resolve_model`).
"""

from __future__ import annotations

import numpy as np

from sb3_r2.baselines import SolveOptions, SolveResult, method_defaults, search_options
from sb3_r2.common.random_state import torch_threads
from sb3_r2.envs.binpack import BinPackEnv
from sb3_r2.r2zero.inference import greedy_packing, load_model
from sb3_r2.r2zero.model_info import instance_side
from sb3_r2.search.game_driver import play_games
from sb3_r2.search.mcts import make_search, random_rollout_evaluator
from sb3_r2.search.selection import PAPER_SEARCH

__all__ = ["PLAIN_MCTS_C_PUCT", "model_for", "play_plain_mcts", "solve_mcts", "solve_r2", "solve_r2_batch", "solve_r2_net"]

#: PUCT constant of the plain MCTS baseline (its values are raw rewards in (0, 1], not ±1).
PLAIN_MCTS_C_PUCT = 0.5


def model_for(items: np.ndarray, dim: int, opts: SolveOptions, kind: str = "r2"):
    """``opts.model``, or the shipped model of ``kind`` nearest to this instance (its item count and side)."""
    items = np.asarray(items)
    return load_model(
        opts.model, dim, n_items=len(items), side=instance_side(items), kind=kind, trust_pickle=opts.trust_pickle
    )


def solve_r2(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """The search guided by the network, ``opts.simulations`` per move (``opts.search``: the model's by default;
    ``opts.incumbent``, ``opts.rollout_mix``: the search-side levers of docs/search_levers.md; unset settings take
    :func:`~sb3_r2.baselines.method_defaults`: roll-outs of ``opts.rollout`` (``R2_DEFAULT_ROLLOUT`` of the dimension)
    mixed in at ``lambda = 0.5``, 128 simulations in 2D; in 3D 56 and the answer polished by 1000 rounds of ruin and
    recreate)."""
    return solve_r2_batch([items], dim, opts)[0]


def solve_r2_batch(items_list: list[np.ndarray], dim: int, opts: SolveOptions) -> list[SolveResult]:
    """:func:`solve_r2` of several instances searched together in lockstep (``R2Zero.solve``'s
    ``n_parallel_games``): the same packings as one at a time."""
    opts = method_defaults("r2", opts, dim=dim)  # options of a solve (the runner's) are resolved already
    r2 = search_options(opts, "binpack", dim)
    rollout = None
    if r2.rollout_mix:  # one roll-out object for the file: it keeps each instance's best completion
        from sb3_r2.baselines.rollouts import make_rollout  # local: numba kernels only for the searches that use them

        rollout = make_rollout(r2.rollout, dim, support=opts.support)
    polish = None
    if r2.polish_iters:
        from sb3_r2.baselines.polish import IncumbentPolish

        polish = IncumbentPolish(r2.polish_iters, support=opts.support, seed=opts.seed)
    # one search per instance size: the env (and its candidate limit K) is sized for the largest set it holds
    sizes = [len(x) for x in items_list]
    out: list[dict] = [{}] * len(items_list)
    for n in dict.fromkeys(sizes):
        group = [k for k, m in enumerate(sizes) if m == n]
        model = model_for(items_list[group[0]], dim, opts)
        # model.solve pins its own n_threads; the file of a model saved with n_threads=None would not
        with torch_threads(1):
            solved = model.solve(
                [np.asarray(items_list[k]) for k in group],
                options=r2,
                support=opts.support,
                n_parallel_games=len(group),
                rollout=rollout,
                polish=polish,
            )
        for k, res in zip(group, solved):
            out[k] = res
    extra = {"simulations": r2.n_simulations}
    if (r2.search or model.search) != PAPER_SEARCH:  # the paper's solutions files stay as they were
        extra["search"] = r2.search or model.search
    results = []
    for res in out:
        more = {k: res[k] for k in ("source", "polished") if k in res}
        results.append(SolveResult(res["positions"], res["sizes"], extra={**extra, **more}))
    return results


def solve_r2_net(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """The network alone: masked argmax of the policy at every move, over the env's default candidate set
    for the instance size (the model's own ``K`` may be smaller: a 10-item model on 50 items)."""
    model = model_for(items, dim, opts)
    with torch_threads(1):  # tiny batches: extra threads only contend, and one makes the sums the same anywhere
        pos, size, _ = greedy_packing(model, items, dim, support=opts.support)
    return SolveResult(pos, size)


def play_plain_mcts(env, rollout_env, opts: SolveOptions, c_puct: float):
    """One game of plain MCTS (appendix B) from ``env``'s current state: uniform priors, one random roll-out per
    simulation in ``rollout_env`` (a second env of the same kind), values the raw MDP return (no network, no
    ranking), ``opts.simulations`` per move (``opts.extra["c_puct"]`` overrides ``c_puct``), roll-outs drawn from
    ``opts.seed``. Shared by the bin-packing and TSP ``mcts`` methods.

    :return: the played game's :class:`~sb3_r2.search.game_driver.GameRecord`.
    """
    rng = np.random.default_rng(opts.seed)
    identity = lambda r: np.asarray(r, dtype=np.float64)  # noqa: E731
    search = make_search(
        env,
        random_rollout_evaluator(rollout_env, identity, rng),
        identity,
        n_trees=1,
        n_actions=env.action_space.n,
        c_puct=float(opts.extra.get("c_puct", c_puct)),
        dirichlet_fraction=0.0,
        rng=rng,
    )
    return play_games(search, env, [env.get_state()], n_simulations=opts.simulations).games[0]


def solve_mcts(items: np.ndarray, dim: int, opts: SolveOptions) -> SolveResult:
    """Plain MCTS (appendix B): ``opts.simulations`` per move, uniform priors, one random roll-out each."""
    opts = method_defaults("mcts", opts, dim=dim)
    env = BinPackEnv.sized_for(dim, len(items), support=opts.support)
    env.reset(options={"items": items})
    game = play_plain_mcts(env, BinPackEnv.sized_for(dim, len(items), support=opts.support), opts, PLAIN_MCTS_C_PUCT)
    env.set_state(game.state)
    pos, size = env.packing()
    return SolveResult(pos, size, extra={"simulations": opts.simulations})

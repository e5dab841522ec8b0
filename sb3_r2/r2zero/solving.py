"""Inference with a trained :class:`~sb3_r2.r2zero.R2Zero`: the network alone (:meth:`~R2ZeroSolving.predict`) and
the search guided by it (:meth:`~R2ZeroSolving.solve`, deterministic, one game per instance on the game driver
:func:`~sb3_r2.search.game_driver.play_games`).

:class:`R2ZeroSolving` is mixed into ``R2Zero`` (before SB3's ``BaseAlgorithm``, whose ``predict`` it replaces), as
:class:`~sb3_r2.r2zero.persistence.R2ZeroPersistence` is; it reads the model's settings and builds its searches
with ``R2Zero._make_search``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th

from sb3_r2.common.random_state import torch_threads
from sb3_r2.problems import array_starts
from sb3_r2.r2zero.config import check_setting
from sb3_r2.r2zero.levers import answer
from sb3_r2.search.game_driver import GameRecord, play_games
from sb3_r2.search.leaf_mixing import Rollout, check_mix
from sb3_r2.search.mcts import as_simulator
from sb3_r2.search.options import R2SearchOptions

__all__ = ["R2ZeroSolving"]


class R2ZeroSolving:
    """The inference side of :class:`~sb3_r2.r2zero.R2Zero`: :meth:`predict` and :meth:`solve`."""

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The network alone: masked argmax of the policy logits (``deterministic=False`` samples).

        Unlike SB3's default, ``deterministic`` is ``True``: R2's network is used greedily (appendix C).
        Use :meth:`solve` for MCTS at inference.

        :param action_masks: legal actions, ``(K,)`` or ``(B, K)`` bool, as sb3-contrib's ``MaskablePPO.predict``
            takes them (``MaskableEvalCallback`` and ``sb3_contrib.common.maskable.evaluation.evaluate_policy``
            pass them): the logits of the actions it forbids are masked out. ``None``: the observation's
            ``"action_mask"`` alone (which the network reads in any case).
        """
        if action_masks is None:
            return self.policy.predict(observation, state, episode_start, deterministic)
        return _predict_masked(self.policy, observation, np.asarray(action_masks), deterministic), state

    def solve(
        self,
        env_or_items: Any,
        *,
        states: list[Any] | None = None,
        n_simulations: int | None = None,
        c_puct: float | None = None,
        n_parallel_games: int = 50,
        support: bool = True,
        search: str | None = None,
        max_considered_actions: int | None = None,
        incumbent: bool = True,
        rollout_mix: float = 0.0,
        rollout: Rollout | None = None,
        options: R2SearchOptions | None = None,
        polish: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[float, np.ndarray, np.ndarray] | None] | None = None,
    ) -> dict[str, Any] | list[dict[str, Any]]:
        """Solve with the search guided by the network, deterministically: no exploration noise, tree reuse, and
        the search's choice at every move (PUCT: the most visited; Gumbel: sequential halving's survivor).

        Any searchable env works (:mod:`sb3_r2.common.protocol`): the search only steps the env and restores its
        states. It runs on :attr:`n_threads` torch threads (1 by default), so a model gives the same results on
        every machine.

        The defaults here are the model's own settings and the network alone (no roll-outs): the algorithm knows no
        problem, so it cannot build a roll-out. ``sb3-r2 solve --method r2`` decides its settings for the problem and
        dimension (:func:`sb3_r2.search.options.resolve_search_options`: roll-outs mixed in on bin packing) and
        passes them as ``options``; the same call solves as the command line does (docs/r2zero.md).

        :param env_or_items: a searchable env already ``reset`` (one game from its current state, or from each
            of ``states``), a list of such envs (one game from each env's current state), or, as a convenience,
            arrays of the model's problem: one ``(N, dim)`` item array or a list of them for a bin-packing model,
            one ``(n, 2)`` coordinate array or a list of them for a TSP model.
        :param states: with an env: start states of that env (or of any env of its configuration), one game each.
        :param n_simulations: simulations per move (default: the training setting).
        :param c_puct: PUCT constant (default: the training setting).
        :param n_parallel_games: games searched together for a list of instances, in lockstep (one network call per
            simulation wave for all of them); the packings do not depend on it.
        :param support: centre-of-gravity constraint of the env built for item arrays.
        :param search: ``"puct"`` or ``"gumbel"`` (default: the training setting).
        :param max_considered_actions: Gumbel's root actions ``m`` (default: the training setting).
        :param incumbent: answer with the best complete packing the search reached anywhere in its trees (and,
            with ``rollout_mix``, the best roll-out completion) when it beats the played path (Schadd et al. 2008's
            single-player MCTS); the result then says where it came from, ``"source"``: ``"played"``, ``"tree"`` or
            ``"rollout"`` (whose ``"actions"`` are ``None``: a roll-out's moves need not be env candidates). On by
            default: the search is the same, the answer never worse (measured in docs/search_levers.md); ``False``: the
            played path. Bin packing only (it replays the placements): other envs answer with the played path.
        :param rollout_mix: ``lambda`` of AlphaGo's leaf value ``(1 - lambda) v + lambda z`` (Silver et al. 2016), ``z``
            the ranked return of one completion of the leaf by ``rollout``; ``0``: the network alone.
        :param rollout: the roll-out policy (:class:`~sb3_r2.search.leaf_mixing.Rollout`), needed when ``rollout_mix``
            is above 0; built by the caller that knows the problem, e.g. for bin packing
            ``sb3_r2.baselines.rollouts.make_rollout("ep", dim, support=support)``. One object may serve many calls:
            it keeps its best completion per instance record.
        :param options: the search's settings, every default decided
            (:class:`~sb3_r2.search.options.R2SearchOptions`, whose ``search`` and ``max_considered_actions`` may
            still be ``None``: the model's); they replace ``n_simulations``, ``search``, ``max_considered_actions``,
            ``incumbent`` and ``rollout_mix``, which are then left at their defaults. Their ``polish_iters`` above 0
            needs ``polish``.
        :param polish: a local search run on each answer's packing, ``polish(items, positions, sizes) -> (reward,
            positions, sizes)`` of a better packing, or ``None`` when it found none; built by the caller that knows the
            problem (bin packing: ``sb3_r2.baselines.polish.IncumbentPolish(iterations, support=..., seed=...)``). A
            packing it finds is the answer when its reward is higher (then ``"actions"`` is ``None``, ``"polished"``
            ``True``, and ``"source"`` says where the packing it polished came from). Bin packing only; ``None``: no
            polishing.
        :return: per game ``{"reward", "actions", "info"}`` (plus ``"positions"``, ``"sizes"`` for item arrays,
            ``"tour"``, ``"length"`` for coordinate arrays); a list for a list of instances, envs or states.
        """
        if options is not None:
            if (n_simulations, search, max_considered_actions, incumbent, rollout_mix) != (None, None, None, True, 0.0):
                raise ValueError("give the search settings either as options= or one by one, not both")
            n_simulations, search, incumbent = options.n_simulations, options.search, options.incumbent
            max_considered_actions, rollout_mix = options.max_considered_actions, options.rollout_mix
        n_simulations = self.n_simulations if n_simulations is None else check_setting("n_simulations", n_simulations)
        kind = self.search if search is None else check_setting("search", search)
        m = (
            self.max_considered_actions
            if max_considered_actions is None
            else check_setting("max_considered_actions", max_considered_actions)
        )
        if not isinstance(incumbent, bool):
            raise ValueError(f"incumbent must be True or False, got {incumbent!r}")
        rollout_mix = check_mix(rollout_mix)
        if rollout_mix > 0 and rollout is None:
            raise ValueError(
                "rollout_mix > 0 needs a roll-out policy: pass rollout= (bin packing: "
                "sb3_r2.baselines.rollouts.make_rollout(name, dim, support=...))"
            )
        if options is not None and options.polish_iters and polish is None:
            raise ValueError(
                "polish_iters > 0 needs the polish object: pass polish= (bin packing: "
                "sb3_r2.baselines.polish.IncumbentPolish(iterations, support=..., seed=...))"
            )
        if polish is not None and not callable(polish):
            raise ValueError(f"polish must be callable on (items, positions, sizes), got {polish!r}")
        if rollout is not None and not callable(rollout):
            raise ValueError(f"rollout must be a roll-out policy (callable on states and returns), got {rollout!r}")
        if isinstance(n_parallel_games, bool) or not isinstance(n_parallel_games, (int, np.integer)) or n_parallel_games < 1:
            raise ValueError(f"n_parallel_games must be an integer >= 1, got {n_parallel_games!r}")
        levers = {"incumbent": incumbent, "rollout_mix": rollout_mix, "rollout": rollout, "polish": polish}
        with torch_threads(self.n_threads):
            return self._solve(
                env_or_items,
                states=states,
                n_simulations=n_simulations,
                c_puct=c_puct,
                n_parallel_games=int(n_parallel_games),
                support=support,
                search=kind,
                m=m,
                levers=levers,
            )

    def _solve(self, env_or_items: Any, *, states, n_simulations, c_puct, n_parallel_games, support, search, m, levers) -> Any:
        rollout = levers["rollout"] if levers["rollout_mix"] > 0 else None

        def play(sim: Any, states: list[Any]) -> list[dict[str, Any]]:
            # the incumbent's answer replays its placements and reads its packing back from the env: bin packing only
            incumbent = levers["incumbent"] and hasattr(sim, "packing")
            tree_search = self._make_search(
                sim,
                len(states),
                c_puct=c_puct,
                search=search,
                max_considered_actions=m,
                track_incumbent=incumbent,
                rollout=rollout,
                rollout_mix=levers["rollout_mix"],
            )
            games = play_games(tree_search, sim, states, n_simulations=n_simulations).games
            polish = levers["polish"] if hasattr(sim, "packing") else None
            if not incumbent and polish is None:
                return [_result(g) for g in games]
            return [
                answer(g, env=sim, start=states[g.game], rollout=rollout if incumbent else None, polish=polish) for g in games
            ]

        def play_blocks(sim: Any, starts: list[Any]) -> list[dict[str, Any]]:
            out: list[dict[str, Any]] = []
            # one search per block (not a pool over all): each block's network calls batch the same games as before
            for lo in range(0, len(starts), n_parallel_games):
                out += play(sim, starts[lo : lo + n_parallel_games])
            return out

        if hasattr(env_or_items, "step"):
            sim = as_simulator(env_or_items)
            if states is None:
                res = play(sim, [sim.get_state()])[0]
                if res["state"] is not None:  # the env ends at the answer (the played path's end, as before)
                    sim.set_state(res["state"])
                return res
            return play_blocks(sim, list(states))
        if states is not None:
            raise TypeError("states= needs an env to play them in as the first argument")
        if isinstance(env_or_items, (list, tuple)) and env_or_items and all(hasattr(e, "step") for e in env_or_items):
            sims = [as_simulator(e) for e in env_or_items]
            return play_blocks(sims[0], [s.get_state() for s in sims])
        single = isinstance(env_or_items, np.ndarray) and env_or_items.ndim == 2
        item_sets = [np.asarray(env_or_items)] if single else [np.asarray(x) for x in env_or_items]
        if not item_sets:
            return []
        # the problem's adapter: the arrays' env and start states, the model's width checks, each result's answer
        reward = getattr(self, "env_reward", "length")
        env, starts, finish = array_starts(self.observation_space, item_sets, support=support, reward=reward)
        out = play_blocks(env, starts)
        for res in out:
            finish(env, res)
        return out[0] if single else out


@th.no_grad()
def _predict_masked(policy: Any, observation: Any, action_masks: np.ndarray, deterministic: bool) -> np.ndarray:
    """``policy.predict`` with the logits of the actions ``action_masks`` forbids set to ``finfo.min``."""
    policy.set_training_mode(False)
    obs, vectorized = policy.obs_to_tensor(observation)
    logits, _ = policy(obs)
    n, k = logits.shape
    if action_masks.size != n * k:
        raise ValueError(f"action_masks has {action_masks.size} entries, expected {n} x {k} (observations x actions)")
    mask = th.as_tensor(action_masks.reshape(n, k).astype(bool), device=logits.device)
    if not bool(mask.any(dim=1).all()):
        raise ValueError("action_masks forbids every action of an observation")
    logits = logits.masked_fill(~mask, th.finfo(logits.dtype).min)
    actions = logits.argmax(dim=-1) if deterministic else th.distributions.Categorical(logits=logits).sample()
    out = actions.cpu().numpy()
    return out if vectorized else out.squeeze(axis=0)


def _result(game: GameRecord) -> dict[str, Any]:
    return {"reward": game.episode_return, "actions": game.moves, "info": game.info, "state": game.state}

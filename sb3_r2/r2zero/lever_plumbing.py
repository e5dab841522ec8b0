"""The self-play levers' part of :class:`~sb3_r2.r2zero.R2Zero` (``docs/training.md``): how a finished game is
ranked and augmented when a lever is on, the expert self-play evaluator, and Reanalyse's targets. Every lever is off by
default, and then each method here is the paper's Algorithm 1 step it replaces.

The mechanics of mirroring and of self-competition's greedy play are in :mod:`sb3_r2.r2zero.selfplay_levers`; this
mixin holds the state they need (a copy of the env to replay games in, the states of the games in ``D``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_r2.r2zero.selfplay_levers import greedy_return, is_binpack, mirrored_moves
from sb3_r2.search.game_driver import GameRecord

__all__ = ["R2ZeroLevers"]


class R2ZeroLevers:
    """Mixed into :class:`~sb3_r2.r2zero.R2Zero`; reads its settings (``self_competition``, ``mirror_augment``,
    ``reanalyse_fraction``, ``selfplay_rollout_mix``, ...).

    :ivar selfplay_rollout: expert self-play's roll-out, a function of no argument returning a fresh roll-out
        object (:class:`sb3_r2.search.leaf_mixing.Rollout`, e.g. ``functools.partial(
        sb3_r2.baselines.rollouts.make_rollout, "ep", dim, support=True)``), called once per iteration since a
        roll-out keeps every instance's best completion; given by the caller that knows the problem (``sb3-r2
        train`` gives the ep roll-out), not saved with the model. Needed when ``selfplay_rollout_mix > 0``.
    """

    selfplay_rollout: Callable[[], Any] | None = None

    def _lever_env(self, sim: Any) -> Any:
        """The copy of the simulator the self-play levers replay games in (bin packing only)."""
        if self._aux_env is None:
            if not is_binpack(sim):
                levers = "mirror_augment, selfplay_incumbent, self_competition and reanalyse"
                raise ValueError(f"{levers} need a bin-packing env, not {type(sim).__name__}")
            self._aux_env = copy.deepcopy(sim)
        return self._aux_env

    def _expert_rollout(self) -> Callable[[], Any] | None:
        """Expert self-play's roll-out maker (:attr:`selfplay_rollout`), ``None`` when ``selfplay_rollout_mix`` is 0.

        :raises ValueError: ``selfplay_rollout_mix > 0`` and no roll-out given.
        """
        if self.selfplay_rollout_mix == 0:
            return None
        if self.selfplay_rollout is None:
            raise ValueError(
                "selfplay_rollout_mix > 0 needs a roll-out: set selfplay_rollout, e.g. R2Zero(..., selfplay_rollout="
                "functools.partial(sb3_r2.baselines.rollouts.make_rollout, 'ep', dim, support=True))"
            )
        return self.selfplay_rollout

    def _selfplay_rollout(self) -> Any:
        """A new roll-out for this iteration's self-play search (``None`` without expert self-play), whose values the
        search mixes into the network's, ``(1 - lambda) v + lambda z`` (AlphaGo's mixing, Silver et al. 2016; expert
        iteration with a stronger expert, Anthony et al. 2017)."""
        make = self._expert_rollout()
        return None if make is None else make()

    def _rank_return(self, ret: float, start: Any, expert_return: float | None) -> tuple[float, float]:
        """``(z, threshold)`` of a game's return, recorded in ``B``: eq. 2 against the buffer, or against the
        instance's greedy play (``self_competition``), or with ``B`` recording the expert's best (``expert_return``)."""
        buf = self.reward_buffer
        if self.self_competition:
            # the instance's own earlier result: the (frozen) network's greedy play of it
            thr = greedy_return(self.policy, self._lever_env(self._sim), start)
            buf.add(ret)
            return buf.rank(ret, threshold=thr), thr
        if expert_return is not None:
            buf.add(max(ret, expert_return))
            thr = buf.threshold()
            return buf.rank(ret, threshold=thr), thr
        return buf.add_and_rank(ret)

    def _training_moves(self, game: GameRecord, start: Any) -> tuple[list, list, list, list | None, list[Any]]:
        """A game's ``(observations, masks, policy targets, items, mirrored states)`` for ``D``: its own moves, and with
        ``mirror_augment`` their mirrors (targets carried, or searched where they do not carry)."""
        key = self.policy.item_key
        items = game.extras.get(key) if key is not None else None
        obs, masks, pis = game.observations, game.masks, game.policy_targets
        if not self.mirror_augment:
            return obs, masks, pis, items, []
        mirrors, carried = mirrored_moves(self._lever_env(self._sim), start, game.moves, pis, item_key=key)
        m_pis = mirrors["pis"]
        searched = [k for k, pi in enumerate(m_pis) if pi is None]
        if searched:  # no exact image of the visits: a search of the mirrored state with the current network
            found = self._reanalyse([mirrors["states"][k] for k in searched], [mirrors["masks"][k] for k in searched])
            for k, pi in zip(searched, found):
                m_pis[k] = pi
        self._lever_stats.append(carried)
        items = None if items is None else [*items, *mirrors["items"]]
        return [*obs, *mirrors["actions"]], [*masks, *mirrors["masks"]], [*pis, *m_pis], items, mirrors["states"]

    def _game_states(self, start: Any, game: GameRecord) -> list[Any]:
        """The state before every move of a finished game, replayed from its start in the levers' env."""
        env = self._lever_env(self._sim)
        env.set_state(start)
        states = []
        for action in game.moves:
            states.append(env.get_state())
            env.step(int(action))
        return states

    def _flat_states(self, n_samples: int) -> list[Any]:
        """One state (or ``None``) per sample of ``D.flat()``: the replay's newest games are the ones recorded here."""
        flat = [s for game in self._replay_states for s in game]
        return [None] * (n_samples - len(flat)) + flat[max(len(flat) - n_samples, 0) :]

    def _reanalyse(self, states: list[Any], masks: list[np.ndarray]) -> list[np.ndarray]:
        """Policy targets of ``states`` from a search of ``reanalyse_simulations`` guided by the current network.

        :param masks: each state's stored (trimmed) mask: the new target is cut to its length.
        """
        search = self._make_search(self._lever_env(self._sim), len(states))
        search.set_roots(list(range(len(states))), states, None)
        out = search.search(list(range(len(states))), self.reanalyse_simulations, add_noise=False)
        return [out.policy_target[i, : len(mk)].astype(np.float32) for i, mk in enumerate(masks)]

    def _reanalysed(self, batch: list, idx: np.ndarray, states: list[Any], n_re: int) -> list:
        """``batch`` with the policy targets of its first ``n_re`` samples (those with a state) recomputed."""
        redo = [k for k in range(n_re) if states[idx[k]] is not None]
        if not redo:
            return batch
        self.policy.set_training_mode(False)
        new = self._reanalyse([states[idx[k]] for k in redo], [batch[k][1] for k in redo])
        for k, pi_new in zip(redo, new):
            batch[k] = (batch[k][0], batch[k][1], pi_new, *batch[k][3:])
        self.policy.set_training_mode(True)
        return batch

    def _record_lever_stats(self) -> None:
        if self._lever_stats:
            self._selfplay_stats["r2/mirror_carried"] = float(np.nanmean(self._lever_stats))
            self._lever_stats = []

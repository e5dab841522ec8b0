"""Algorithm 1's inner loop for :class:`~sb3_r2.r2zero.R2Zero`: play an iteration's games with MCTS guided by the
network (``n_parallel_games`` games searched in lockstep), rank each finished game against the ranked-reward buffer
(eq. 2) and store its moves in ``D``, counting every move as SB3's ``on_step`` sees it.

With ``n_workers > 0`` the games are played on Ray workers (:mod:`sb3_r2.r2zero.distributed_selfplay`), given what
they need (:class:`~sb3_r2.common.distributed.WorkerSpec`, the weights and the frozen threshold of the iteration),
and ranked here, by the same :meth:`R2ZeroSelfPlay._rank_game`; both paths return a
:class:`~sb3_r2.r2zero.selfplay_iteration.SelfPlayIteration`, logged once.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_r2.common.distributed import FrozenRankedValue, WorkerSpec
from sb3_r2.common.monitor_rows import env_monitors, record_episode
from sb3_r2.r2zero.selfplay_iteration import SelfPlayIteration
from sb3_r2.search.game_driver import GameRecord, Move, play_games

__all__ = ["R2ZeroSelfPlay"]


class R2ZeroSelfPlay:
    """Mixed into :class:`~sb3_r2.r2zero.R2Zero`: self-play and the ranking of its games."""

    def _rank_game(
        self, game: GameRecord, played: SelfPlayIteration, *, start: Any = None, expert_return: float | None = None
    ) -> float:
        """Rank a finished game against the buffer (eq. 2), store its moves in ``D``, fill its ``info``'s episode keys,
        write its row to the env's ``Monitor`` files (:mod:`sb3_r2.common.monitor_rows`) and add it to ``played``;
        returns its ``z``.

        :param start: the game's start state (read by ``mirror_augment`` and ``self_competition``).
        :param expert_return: with ``selfplay_incumbent``, the best return the game's search found, which ``B``
            records instead of the played one.
        """
        z, thr = self._rank_return(game.episode_return, start, expert_return)
        obs, masks, pis, items, mirrored_states = self._training_moves(game, start)
        self.replay_buffer.add_game(obs, masks, pis, z, items=items)
        if self.reanalyse_fraction > 0:
            self._replay_states.append(self._game_states(start, game) + mirrored_states)
        info = game.info
        info["episode"] = {"r": game.episode_return, "l": game.length, "t": round(time.time() - self.start_time / 1e9, 6)}
        info["ranked_reward"], info["rank_threshold"] = z, thr
        # R2Zero's buffer is watched as the wrappers' are: a coin-flip ranking (e.g. every game cut by a TimeLimit)
        self._ranked_watch.episode_end(
            info, truncated=bool(info.get("TimeLimit.truncated", False)), rank_truncated=True, buffer=self.reward_buffer
        )
        for monitor in env_monitors(self.env):  # the game never stepped through it: its row, as Monitor.step writes
            record_episode(monitor, game.episode_return, game.length, info)
        self._update_info_buffer([info], np.array([True]))  # SB3's: rollout/success_rate from info["is_success"]
        self._episode_num += 1
        played.add(z, thr)
        return z

    def _count_move(self, callback: BaseCallback, action: int, reward: float, done: bool, info: dict[str, Any]) -> bool:
        """Count a played move and call ``on_step`` with its ``dones``/``infos``; ``False``: stop training."""
        self.num_timesteps += 1
        dones, infos = np.array([done]), [info]
        rewards, actions = np.array([reward], np.float32), np.array([action])
        callback.update_locals({"self": self, "dones": dones, "infos": infos, "rewards": rewards, "actions": actions})
        return bool(callback.on_step())

    def _self_play(self, sim: Any, callback: BaseCallback) -> bool:
        """Play one iteration's games (Algorithm 1, inner loop); ``False`` when a callback stops training."""
        t0 = time.perf_counter()
        callback.on_rollout_start()
        played = self._play_on_workers(sim, callback) if self.n_workers > 0 else self._play_here(sim, callback)
        if played.stopped:
            return False
        self._last_win_rate = sum(z > 0 for z in played.ranked) / max(len(played.ranked), 1)
        self._last_threshold = played.thresholds[-1] if played.thresholds else float("nan")
        self._sims_per_second = played.simulations / max(played.search_s, 1e-9)
        games_per_s = len(played.ranked) / max(time.perf_counter() - t0, 1e-9)
        self._selfplay_stats = {"time/games_per_second": games_per_s, **played.stats}
        self._record_lever_stats()
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _worker_spec(self) -> WorkerSpec:
        """What the self-play workers are built from: a copy of the env, the network's class and the search's settings."""
        return WorkerSpec(
            env=self.env.envs[0],
            policy_class=self.policy_class,
            observation_space=self.observation_space,
            action_space=self.action_space,
            policy_kwargs=dict(self.policy_kwargs),
            search={
                "kind": self.search,
                "c_puct": self.c_puct,
                "dirichlet_alpha": self.dirichlet_alpha,
                "dirichlet_fraction": self.dirichlet_fraction,
                "max_considered_actions": self.max_considered_actions,
                "gumbel_scale": self.gumbel_scale,
            },
            n_simulations=self.n_simulations,
            temperature=self.temperature,
            n_threads=1 if self.n_threads is None else self.n_threads,
            rollout_mix=self.selfplay_rollout_mix,
            rollout=self._expert_rollout(),
        )

    def _play_on_workers(self, sim: Any, callback: BaseCallback) -> SelfPlayIteration:
        """The iteration's games played by Ray workers, ranked here in game order and their moves counted."""
        if self._collector is None:
            from sb3_r2.r2zero.distributed_selfplay import DistributedSelfPlay, chunk_size  # imports Ray

            self._collector = DistributedSelfPlay(
                self._worker_spec(),
                sim,
                n_workers=self.n_workers,
                ray_address=self.ray_address,
                games_per_iteration=self.episodes_per_iteration,
                chunk_size=chunk_size(self.chunk_games, self.n_parallel_games, self.episodes_per_iteration),
                seed=self.seed,
                async_selfplay=self.async_selfplay,
                max_policy_lag=self.max_policy_lag,
            )
        weights = {k: v.detach().cpu().numpy() for k, v in self.policy.state_dict().items()}
        buf = self.reward_buffer
        threshold = None if self.percentile is None or len(buf) == 0 else float(buf.threshold())
        terminal = FrozenRankedValue(threshold, buf.max_reward, rank_free=self.percentile is None)
        played = SelfPlayIteration()
        for game, start in self._collector.games(self._iteration, weights, terminal):
            self._rank_game(game, played, start=start)
            for t in range(game.length):
                if not self._count_move(callback, game.moves[t], game.rewards[t], t == game.length - 1, game.infos[t]):
                    played.stopped = True
                    return played
        self._collector.finish(self._iteration, played)
        return played

    def _play_here(self, sim: Any, callback: BaseCallback) -> SelfPlayIteration:
        """The iteration's games played in this process, ``n_parallel_games`` of them in lockstep, each ranked the
        moment it ends."""
        n_games = self.episodes_per_iteration
        b = min(self.n_parallel_games, n_games)
        # built complete for each iteration: expert self-play takes a new roll-out each iteration (it keeps the best
        # completion of every instance it saw)
        rollout = self._selfplay_rollout()
        search = self._search = self._make_search(
            sim, b, track_incumbent=self.selfplay_incumbent, rollout=rollout, rollout_mix=self.selfplay_rollout_mix
        )
        if self.selfplay_incumbent:
            self._lever_env(sim)  # bin packing only: refused before the first game
        played = SelfPlayIteration()
        starts: list[Any] = []
        sims_before, search_before = search.stats["simulations"], search.stats["search_s"]

        def start() -> Any:
            sim.reset()
            starts.append(sim.get_state())
            return starts[-1]

        def on_game(game: GameRecord) -> None:
            # ranked now, not after the iteration: the threshold it moves is the one the games in flight are searched
            # against (their terminal values), as in the paper's sequential self-play
            expert = None
            if self.selfplay_incumbent:
                found = [game.episode_return] if game.incumbent is None else [game.episode_return, game.incumbent[0]]
                best = None if rollout is None else rollout.best_for(starts[game.game].inst)
                expert = max(found + ([] if best is None else [best[0]]))
            self._rank_game(game, played, start=starts[game.game], expert_return=expert)

        def on_move(move: Move) -> bool:
            return self._count_move(callback, move.action, move.reward, move.done, move.info)

        # the search's own self-play rule: Gumbel plays its (sampled) choice (Danihelka et al. 2022), PUCT samples visits
        choose = search.selection.move_rule(self._rng, self.temperature)
        item_key = self.policy.item_key
        result = play_games(
            search,
            sim,
            start,
            n_simulations=self.n_simulations,
            choose=choose,
            n_games=n_games,
            add_noise=True,
            record=True,
            on_move=on_move,
            on_game=on_game,
            record_keys=() if item_key is None else (item_key,),
        )
        played.stopped = result.stopped
        played.simulations = search.stats["simulations"] - sims_before
        played.search_s = search.stats["search_s"] - search_before
        return played

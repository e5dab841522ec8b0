"""The learner side of distributed self-play: deal an iteration's games to Ray workers, rank what comes back.

:class:`DistributedSelfPlay` is what :meth:`R2Zero._self_play <sb3_r2.r2zero.R2Zero>` runs when ``n_workers > 0``.
Each iteration (R2 paper, Algorithm 1) it

1. draws the ``episodes_per_iteration`` start states from the learner's env, in game order, and cuts them into
   chunks of ``min(chunk_games, n_parallel_games)`` games (the lockstep batch of one worker, never a function of the
   worker count; :class:`~sb3_r2.common.distributed.Chunk`),
   each with a generator seeded from ``(seed, iteration, first game index)``;
2. puts the network weights in Ray's object store once (``ray.put``) with the frozen ranking threshold of the
   iteration, and hands chunks to idle workers (:class:`~sb3_r2.common.distributed.GameWorker`);
3. ranks every finished game against the learner's **one** ranked-reward buffer, in game-index order whatever
   the order the chunks come back in (RLlib's AlphaZero kept one buffer per worker: Algorithm 1 has one), fills the
   replay ``D`` and calls ``on_step`` once per move of every game, with ``dones``/``infos`` as in-process.

A worker that dies (its task raises ``RayActorError``) is replaced by a new actor and its chunk is played again,
from the same start states and seed: no game is lost, none counted twice, and the result is what it would have been.

With ``async_selfplay`` the chunks of the next ``max_policy_lag`` iterations are handed out before the learner
trains, with the weights it has then: the workers play while it trains, and a game's weights lag the learner's by
at most ``max_policy_lag`` iterations (logged as ``time/policy_lag``). That run depends on timing; the synchronous
one does not (the same ranked rewards and parameters with 1 or N workers).
"""

from __future__ import annotations

import bisect
import time
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_r2.common.distributed import Chunk, FrozenRankedValue, PlayedChunk, WorkerSpec, init_ray, remote_worker_class

if TYPE_CHECKING:
    from sb3_r2.r2zero.r2zero import R2Zero

__all__ = ["DistributedSelfPlay"]


class DistributedSelfPlay:
    """Ray workers playing an :class:`~sb3_r2.r2zero.R2Zero` model's self-play games (started here, one per
    ``n_workers``; :meth:`shutdown` ends them).

    :param model: the learner.
    :param sim: the learner's simulator, which draws the start states.
    """

    def __init__(self, model: R2Zero, sim: Any) -> None:
        self.model, self.sim = model, sim
        self.ray = init_ray(model.ray_address, model.n_workers)
        spec = WorkerSpec(
            env=model.env.envs[0],
            policy_class=model.policy_class,
            observation_space=model.observation_space,
            action_space=model.action_space,
            policy_kwargs=dict(model.policy_kwargs),
            search={
                "kind": model.search,
                "c_puct": model.c_puct,
                "dirichlet_alpha": model.dirichlet_alpha,
                "dirichlet_fraction": model.dirichlet_fraction,
                "max_considered_actions": model.max_considered_actions,
                "gumbel_scale": model.gumbel_scale,
            },
            n_simulations=model.n_simulations,
            temperature=model.temperature,
            n_threads=1 if model.n_threads is None else model.n_threads,
            rollout_mix=model.selfplay_rollout_mix,
            rollout=model._expert_rollout(),
        )
        self._spec = self.ray.put(spec)
        n_chunks = -(-model.episodes_per_iteration // self.chunk_size)
        if n_chunks < model.n_workers:
            warnings.warn(
                f"R2Zero: an iteration has {n_chunks} chunk(s) of {self.chunk_size} games for "
                f"n_workers={model.n_workers}: {model.n_workers - n_chunks} worker(s) idle; lower chunk_games",
                stacklevel=4,
            )
        cpus = self.ray.cluster_resources().get("CPU", 0)
        if cpus < model.n_workers:  # each worker asks for one CPU: the others would wait for ever
            raise ValueError(f"n_workers={model.n_workers} needs {model.n_workers} CPUs, this Ray has {cpus:g}")
        self._actor_class = remote_worker_class()
        self.workers: list[Any] = [self._actor_class.remote(self._spec) for _ in range(model.n_workers)]
        self.restarts = 0  # workers replaced
        self.replayed = 0  # chunks handed out again after their worker died
        self.played_by: list[tuple[int, int]] = []  # (iteration, worker pid) of every ingested chunk, in order
        # a run without a seed still derives every chunk's seed from one root, drawn here
        self._root = model.seed if model.seed is not None else int(np.random.SeedSequence().entropy % 2**63)
        self._per_worker = 2 if model.async_selfplay else 1  # async: one queued behind the running one
        self._pending: list[Chunk] = []  # planned, not handed out, by seq
        self._inflight: dict[Any, tuple[int, Chunk, Any]] = {}  # ref -> (worker slot, chunk, actor)
        self._results: dict[int, PlayedChunk] = {}
        self._plans: dict[int, list[int]] = {}  # iteration -> its chunks' seqs
        self._seq = 0
        self._starts: dict[int, list[Any]] = {}  # seq -> its chunk's start states, until ingested (the levers read them)
        self._weights: tuple[int, Any, FrozenRankedValue] | None = None
        self._window_start: float | None = None  # end of the previous collection: the iteration's training is in it
        self._busy_s = 0.0

    @property
    def chunk_size(self) -> int:
        """Games per chunk: ``chunk_games``, at most ``n_parallel_games`` and the iteration's games."""
        m = self.model
        return min(m.chunk_games, m.n_parallel_games, m.episodes_per_iteration)

    # ------------------------------------------------------------------ planning and dispatch
    def _plan(self, iteration: int) -> None:
        """Draw the iteration's start states (the learner's env, in game order) and cut them into chunks."""
        m = self.model
        n, b = m.episodes_per_iteration, self.chunk_size
        starts = []
        for _ in range(n):
            self.sim.reset()
            starts.append(self.sim.get_state())
        seqs = []
        for first in range(0, n, b):
            chunk = Chunk(self._seq, iteration, first, starts[first : first + b], [self._root, iteration, first])
            self._starts[self._seq] = chunk.starts
            bisect.insort(self._pending, chunk, key=lambda c: c.seq)
            seqs.append(self._seq)
            self._seq += 1
        self._plans[iteration] = seqs

    def _put_weights(self) -> None:
        m = self.model
        weights = {k: v.detach().cpu().numpy() for k, v in m.policy.state_dict().items()}
        buf = m.reward_buffer
        threshold = None if m.percentile is None or len(buf) == 0 else float(buf.threshold())
        terminal = FrozenRankedValue(threshold, buf.max_reward, rank_free=m.percentile is None)
        self._weights = (m._iteration, self.ray.put(weights), terminal)

    def _dispatch(self) -> None:
        """Hand planned chunks to workers with free room, in seq order."""
        load = [0] * len(self.workers)
        for slot, _, _ in self._inflight.values():
            load[slot] += 1
        while self._pending:
            slot = min(range(len(load)), key=load.__getitem__)
            if load[slot] >= self._per_worker:
                return
            chunk = self._pending.pop(0)
            version, weights, terminal = self._weights
            actor = self.workers[slot]
            self._inflight[actor.play.remote(chunk, version, weights, terminal)] = (slot, chunk, actor)
            load[slot] += 1

    def _wait(self) -> None:
        """Wait for a chunk; a dead worker is replaced and its chunk handed out again."""
        ray = self.ray
        ready, _ = ray.wait(list(self._inflight), num_returns=1)
        for ref in ready:
            slot, chunk, actor = self._inflight.pop(ref)
            try:
                played = ray.get(ref)
            except ray.exceptions.RayActorError:
                if self.workers[slot] is actor:  # not replaced yet (another of its chunks may have failed first)
                    ray.kill(actor, no_restart=True)
                    self.workers[slot] = self._actor_class.remote(self._spec)
                    self.restarts += 1
                bisect.insort(self._pending, chunk, key=lambda c: c.seq)
                self.replayed += 1
                continue
            self._results[chunk.seq] = played
            self._busy_s += played.busy_s
        self._dispatch()

    # ------------------------------------------------------------------ one iteration
    def collect(self, callback: BaseCallback) -> bool:
        """Play and ingest one iteration's games; ``False`` when a callback stopped training."""
        m = self.model
        t0 = time.perf_counter()
        window_start = self._window_start if self._window_start is not None else t0
        callback.on_rollout_start()
        iteration = m._iteration
        self._put_weights()
        if iteration not in self._plans:
            self._plan(iteration)
        self._dispatch()
        wait_s, wins, finished, lags, sims, search_s = 0.0, 0, 0, [], 0, 0.0
        thresholds: list[float] = []
        for seq in self._plans.pop(iteration):
            while seq not in self._results:
                tw = time.perf_counter()
                self._wait()
                wait_s += time.perf_counter() - tw
            played = self._results.pop(seq)
            starts = self._starts.pop(seq)
            self.played_by.append((iteration, played.worker))
            sims, search_s = sims + played.simulations, search_s + played.search_s
            for game, start in zip(played.games, starts):
                z, thr = m._rank_game(game, start=start)
                wins, finished = wins + (z > 0), finished + 1
                thresholds.append(thr)
                lags.append(iteration - played.version)
                for t in range(game.length):
                    done = t == game.length - 1
                    if not m._count_move(callback, game.actions[t], game.rewards[t], done, game.infos[t]):
                        return False
        if m.async_selfplay:  # the next iterations' games, played while the learner trains
            for ahead in range(iteration + 1, iteration + 1 + m.max_policy_lag):
                if ahead not in self._plans:
                    self._plan(ahead)
            self._dispatch()
        now = time.perf_counter()
        window = max(now - window_start, 1e-9)
        busy, self._busy_s = self._busy_s, 0.0
        m._last_win_rate = wins / max(finished, 1)
        m._last_threshold = thresholds[-1] if thresholds else float("nan")
        m._sims_per_second = sims / max(search_s, 1e-9)
        m._selfplay_stats = {
            "time/games_per_second": finished / max(now - t0, 1e-9),
            "time/worker_utilisation": min(busy / (len(self.workers) * window), 1.0),
            "time/learner_idle": wait_s / window,
            "time/worker_restarts": self.restarts,
        }
        m._record_lever_stats()
        if m.async_selfplay:
            m._selfplay_stats["time/policy_lag"] = float(np.mean(lags)) if lags else 0.0
        self._window_start = now
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def shutdown(self) -> None:
        """End the workers (what they were playing is dropped)."""
        for actor in self.workers:
            try:
                self.ray.kill(actor, no_restart=True)
            except Exception:  # noqa: BLE001 - already gone: nothing to end
                pass
        self.workers = []
        self._inflight.clear()

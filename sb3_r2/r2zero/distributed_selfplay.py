"""The learner side of distributed self-play: deal an iteration's games to Ray workers, rank what comes back.

:class:`DistributedSelfPlay` is what :class:`~sb3_r2.r2zero.R2Zero`'s self-play (:mod:`sb3_r2.r2zero.selfplay`) runs
when ``n_workers > 0``. It knows no model: it is built from the workers' :class:`~sb3_r2.common.distributed.WorkerSpec`
and the learner's simulator, and each iteration (R2 paper, Algorithm 1) it

1. draws the ``episodes_per_iteration`` start states from the learner's env, in game order, and cuts them into
   chunks of ``min(chunk_games, n_parallel_games)`` games (the lockstep batch of one worker, never a function of the
   worker count; :class:`~sb3_r2.common.distributed.Chunk`),
   each with a generator seeded from ``(seed, iteration, first game index)``;
2. puts the network weights the learner gives it in Ray's object store once (``ray.put``) with the frozen ranking
   threshold of the iteration, and hands chunks to idle workers (:class:`~sb3_r2.common.distributed.GameWorker`);
3. gives the learner every finished game in game-index order whatever the order the chunks come back in
   (:meth:`DistributedSelfPlay.games`): the learner ranks each against its **one** ranked-reward buffer (RLlib's
   AlphaZero kept one buffer per worker: Algorithm 1 has one), fills the replay ``D`` and calls ``on_step`` once per
   move, with ``dones``/``infos`` as in-process.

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
from collections.abc import Iterator
from typing import Any

import numpy as np

from sb3_r2.common.distributed import Chunk, FrozenRankedValue, PlayedChunk, WorkerSpec, init_ray, remote_worker_class
from sb3_r2.r2zero.selfplay_iteration import SelfPlayIteration
from sb3_r2.search.game_driver import GameRecord

__all__ = ["DistributedSelfPlay", "chunk_size"]


def chunk_size(chunk_games: int, n_parallel_games: int, episodes_per_iteration: int) -> int:
    """Games per chunk: ``chunk_games``, at most the lockstep batch ``n_parallel_games`` and the iteration's games."""
    return min(chunk_games, n_parallel_games, episodes_per_iteration)


class DistributedSelfPlay:
    """Ray workers playing a learner's self-play games (started here, one per ``n_workers``; :meth:`shutdown` ends
    them).

    :param spec: what every worker is built from.
    :param sim: the learner's simulator, which draws the start states.
    :param n_workers: the workers.
    :param ray_address: the Ray to join (:func:`~sb3_r2.common.distributed.init_ray`).
    :param games_per_iteration: the games of an iteration.
    :param chunk_size: games per chunk (:func:`chunk_size`).
    :param seed: the root of every chunk's seed; ``None``: one drawn here.
    :param async_selfplay: hand out the next iterations' chunks before the learner trains.
    :param max_policy_lag: with ``async_selfplay``, the iterations planned ahead.

    :ivar workers: the worker actors, by slot.
    :ivar restarts: workers replaced.
    :ivar replayed: chunks handed out again after their worker died.
    :ivar played_by: ``(iteration, worker pid)`` of every chunk given to the learner, in order.
    """

    def __init__(
        self,
        spec: WorkerSpec,
        sim: Any,
        *,
        n_workers: int,
        ray_address: str | None,
        games_per_iteration: int,
        chunk_size: int,
        seed: int | None,
        async_selfplay: bool,
        max_policy_lag: int,
    ) -> None:
        self.sim = sim
        self.games_per_iteration, self.chunk_size = games_per_iteration, chunk_size
        self.async_selfplay, self.max_policy_lag = async_selfplay, max_policy_lag
        self.ray = init_ray(ray_address, n_workers)
        self._spec = self.ray.put(spec)
        n_chunks = -(-games_per_iteration // chunk_size)
        if n_chunks < n_workers:
            warnings.warn(
                f"R2Zero: an iteration has {n_chunks} chunk(s) of {chunk_size} games for "
                f"n_workers={n_workers}: {n_workers - n_chunks} worker(s) idle; lower chunk_games",
                stacklevel=5,
            )
        cpus = self.ray.cluster_resources().get("CPU", 0)
        if cpus < n_workers:  # each worker asks for one CPU: the others would wait for ever
            raise ValueError(f"n_workers={n_workers} needs {n_workers} CPUs, this Ray has {cpus:g}")
        self._actor_class = remote_worker_class()
        self.workers: list[Any] = [self._actor_class.remote(self._spec) for _ in range(n_workers)]
        self.restarts = 0
        self.replayed = 0
        self.played_by: list[tuple[int, int]] = []
        # a run without a seed still derives every chunk's seed from one root, drawn here
        self._root = seed if seed is not None else int(np.random.SeedSequence().entropy % 2**63)
        self._per_worker = 2 if async_selfplay else 1  # async: one queued behind the running one
        self._pending: list[Chunk] = []  # planned, not handed out, by seq
        self._inflight: dict[Any, tuple[int, Chunk, Any]] = {}  # ref -> (worker slot, chunk, actor)
        self._results: dict[int, PlayedChunk] = {}
        self._plans: dict[int, list[int]] = {}  # iteration -> its chunks' seqs
        self._seq = 0
        self._starts: dict[int, list[Any]] = {}  # seq -> its chunk's start states, until given to the learner
        self._weights: tuple[int, Any, FrozenRankedValue] | None = None
        self._window_start: float | None = None  # end of the previous collection: the iteration's training is in it
        self._busy_s = 0.0
        self._t0 = self._wait_s = self._search_s = 0.0
        self._simulations = 0
        self._lags: list[int] = []

    # ------------------------------------------------------------------ planning and dispatch
    def _plan(self, iteration: int) -> None:
        """Draw the iteration's start states (the learner's env, in game order) and cut them into chunks."""
        n, b = self.games_per_iteration, self.chunk_size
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
    def games(
        self, iteration: int, weights: dict[str, np.ndarray], terminal: FrozenRankedValue
    ) -> Iterator[tuple[GameRecord, Any]]:
        """Play iteration ``iteration``'s games and yield each ``(game, start state)`` in game order, as its chunk
        comes back (:attr:`GameRecord.rewards` and :attr:`GameRecord.infos` filled); then call :meth:`finish`.

        :param weights: the learner's policy ``state_dict`` as numpy arrays, put in the object store once.
        :param terminal: the frozen ranking threshold the workers' searches value terminal states with.
        """
        self._t0 = time.perf_counter()
        self._wait_s, self._simulations, self._search_s, self._lags = 0.0, 0, 0.0, []
        self._weights = (iteration, self.ray.put(weights), terminal)
        if iteration not in self._plans:
            self._plan(iteration)
        self._dispatch()
        for seq in self._plans.pop(iteration):
            while seq not in self._results:
                tw = time.perf_counter()
                self._wait()
                self._wait_s += time.perf_counter() - tw
            played = self._results.pop(seq)
            starts = self._starts.pop(seq)
            self.played_by.append((iteration, played.worker))
            self._simulations += played.simulations
            self._search_s += played.search_s
            for game, start in zip(played.games, starts):
                self._lags.append(iteration - played.version)
                yield game, start

    def finish(self, iteration: int, played: SelfPlayIteration) -> None:
        """After all of :meth:`games`: with ``async_selfplay`` hand out the next iterations' chunks (played while the
        learner trains); fill ``played``'s simulations, search time and the workers' ``time/`` statistics."""
        if self.async_selfplay:
            for ahead in range(iteration + 1, iteration + 1 + self.max_policy_lag):
                if ahead not in self._plans:
                    self._plan(ahead)
            self._dispatch()
        now = time.perf_counter()
        window = max(now - (self._window_start if self._window_start is not None else self._t0), 1e-9)
        busy, self._busy_s = self._busy_s, 0.0
        played.simulations, played.search_s = self._simulations, self._search_s
        played.stats = {
            "time/worker_utilisation": min(busy / (len(self.workers) * window), 1.0),
            "time/learner_idle": self._wait_s / window,
            "time/worker_restarts": self.restarts,
        }
        if self.async_selfplay:
            played.stats["time/policy_lag"] = float(np.mean(self._lags)) if self._lags else 0.0
        self._window_start = now

    def shutdown(self) -> None:
        """End the workers (what they were playing is dropped)."""
        for actor in self.workers:
            try:
                self.ray.kill(actor, no_restart=True)
            except Exception:  # noqa: BLE001 - already gone: nothing to end
                pass
        self.workers = []
        self._inflight.clear()

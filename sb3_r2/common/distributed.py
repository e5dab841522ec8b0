"""Self-play game workers on Ray: a simulator and a CPU copy of the network, playing chunks of games.

Self-play is where R2 (Laterre et al. 2018, Algorithm 1) spends its time, and its games are independent once the
network weights and the ranking threshold of the iteration are fixed. This module is the worker side of
distributed self-play, as in RLlib's AlphaZero (which carried R2), muzero-general and LightZero: a Ray actor
(:class:`GameWorker`, made remote by :func:`remote_worker_class`) holds a copy of the env and of the policy network,
and plays one :class:`Chunk` of games at a time through the shared game driver
(:func:`~sb3_r2.search.game_driver.play_games`, its games searched in lockstep), with

- the weights of the chunk's iteration (one ``ray.put`` per iteration, loaded once per new version),
- that iteration's ranking threshold, frozen (:class:`FrozenRankedValue`), for the terminal values in search,
- a random generator derived from ``(seed, iteration, first game index)`` of the chunk.

A chunk's games, their lockstep batches (and so the network's float rounding) and its random draws depend only on
the chunk, never on which worker plays it or how many workers there are: results are the same with 1 or N workers,
and a chunk replayed after its worker died gives the same games. The worker returns plain numpy records
(:class:`PlayedChunk` of :class:`~sb3_r2.search.game_driver.GameRecord`); ranking them, the replay, training and
callbacks stay with the learner (:mod:`sb3_r2.r2zero.distributed_selfplay`).

Ray is imported lazily (:func:`import_ray`): the library imports and trains in-process without it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from sb3_r2.search.game_driver import GameRecord, Move, play_games
from sb3_r2.search.mcts import as_simulator, make_search, ranked_values
from sb3_r2.search.simulators import network_evaluator

__all__ = [
    "Chunk",
    "FrozenRankedValue",
    "GameWorker",
    "PlayedChunk",
    "WorkerSpec",
    "import_ray",
    "init_ray",
    "remote_worker_class",
]

RAY_MISSING = "n_workers > 0 needs Ray, which is not installed: pip install 'sb3-r2[ray]' (or n_workers=0 to play in-process)"


def import_ray() -> Any:
    """The ``ray`` module, imported now.

    :raises ImportError: Ray is not installed (one line saying how to get it).
    """
    try:
        import ray
    except ImportError:
        raise ImportError(RAY_MISSING) from None
    return ray


def init_ray(address: str | None, n_workers: int) -> Any:
    """Connect to Ray unless already connected: ``address=None`` starts a local Ray sized to the machine (at least
    one CPU per worker, no dashboard), ``"auto"`` or ``"ray://host:port"`` joins a running cluster.

    :return: the ``ray`` module.
    """
    ray = import_ray()
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=max(os.cpu_count() or 1, n_workers), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    return ray


class FrozenRankedValue:
    """Terminal values of search from a frozen ranking threshold (eq. 2 of the R2 paper): the iteration's snapshot
    of the learner's ranked-reward buffer, so that a worker's searches do not depend on what other workers played.

    :param threshold: the buffer's threshold; ``None``: the buffer was empty (every terminal is worth 0).
    :param max_reward: a return ``>=`` this ranks +1 (``None``: no such rule).
    :param rank_free: Rank-Free R2 (``percentile=None``): the raw return.
    """

    def __init__(self, threshold: float | None, max_reward: float | None, rank_free: bool = False) -> None:
        self.threshold, self.max_reward, self.rank_free = threshold, max_reward, rank_free

    def __call__(self, returns: np.ndarray) -> np.ndarray:
        if self.rank_free:
            return np.asarray(returns, dtype=np.float64).copy()
        if self.threshold is None:
            return np.zeros(np.shape(returns))
        return ranked_values(returns, threshold=self.threshold, max_reward=self.max_reward)


class WorkerSpec(NamedTuple):
    """What a worker is built from, sent once per worker.

    :param env: the env to play (a copy of the learner's; Ray pickles it with cloudpickle).
    :param policy_class: the policy class (with ``evaluate_numpy``), built on the CPU.
    :param observation_space: its observation space.
    :param action_space: its action space.
    :param policy_kwargs: its keyword arguments.
    :param search: :func:`~sb3_r2.search.mcts.make_search` settings (``kind``, ``c_puct``, ...; not the trees).
    :param n_simulations: simulations per move.
    :param temperature: move sampling temperature (PUCT), a float or a function of the move index.
    :param n_threads: torch CPU threads of the worker.
    :param rollout_mix: expert self-play's ``lambda`` (:func:`~sb3_r2.search.mcts.make_search`), 0: off.
    :param rollout: with ``rollout_mix > 0``, a function of no argument returning a fresh roll-out (one per chunk).
    """

    env: Any
    policy_class: type
    observation_space: Any
    action_space: Any
    policy_kwargs: dict[str, Any]
    search: dict[str, Any]
    n_simulations: int
    temperature: float | Callable[[int], float]
    n_threads: int | None
    rollout_mix: float = 0.0
    rollout: Callable[[], Any] | None = None


class Chunk(NamedTuple):
    """A chunk of one iteration's games, played in lockstep by one worker.

    :param seq: the chunk's number in dispatch order (over the whole run).
    :param iteration: the iteration its games belong to.
    :param first_game: index of its first game in the iteration.
    :param starts: the games' start states (the learner's env draws them, in game order).
    :param seed: entropy of the chunk's generator (:class:`numpy.random.SeedSequence`).
    """

    seq: int
    iteration: int
    first_game: int
    starts: list[Any]
    seed: list[int]


class PlayedChunk(NamedTuple):
    """What a worker returns for a :class:`Chunk`.

    :param seq: the chunk's number.
    :param version: the weights version it was played with.
    :param games: its games in game order, with each move's reward and ``info`` (:attr:`GameRecord.rewards`,
        :attr:`GameRecord.infos`), without the final state.
    :param busy_s: seconds the worker spent playing it (weights loading included).
    :param simulations: simulations run.
    :param search_s: seconds in search.
    :param worker: the worker process's id.
    """

    seq: int
    version: int
    games: list[GameRecord]
    busy_s: float
    simulations: int
    search_s: float
    worker: int


class GameWorker:
    """A self-play worker: the env (its simulator) and a CPU copy of the policy network.

    Plain Python (a Ray actor through :func:`remote_worker_class`; tests also call it in-process).

    :param spec: what it is built from.
    """

    def __init__(self, spec: WorkerSpec) -> None:
        import torch as th

        if spec.n_threads is not None:
            th.set_num_threads(spec.n_threads)
        self.spec = spec
        self.sim = as_simulator(spec.env)
        self.policy = spec.policy_class(spec.observation_space, spec.action_space, lambda _: 0.0, **spec.policy_kwargs)
        self.policy.set_training_mode(False)
        self.version: int | None = None
        self.n_actions = int(getattr(getattr(self.sim, "action_space", None), "n", spec.action_space.n))

    def pid(self) -> int:
        return os.getpid()

    def cpu_s(self) -> float:
        """CPU seconds of the worker's process so far (benchmarks)."""
        return time.process_time()

    def _load(self, version: int, weights: dict[str, np.ndarray]) -> None:
        import torch as th

        if version != self.version:
            # the object store's arrays are read-only views: the network gets its own copy
            self.policy.load_state_dict({k: th.from_numpy(np.array(v)) for k, v in weights.items()})
            self.version = version

    def play(self, chunk: Chunk, version: int, weights: dict[str, np.ndarray], terminal: FrozenRankedValue) -> PlayedChunk:
        """Play ``chunk``'s games with the weights ``version`` and the frozen terminal values ``terminal``.

        :param weights: the policy's ``state_dict`` as numpy arrays (Ray resolves the iteration's one object).
        """
        t0 = time.perf_counter()
        self._load(version, weights)
        spec = self.spec
        rng = np.random.default_rng(chunk.seed)

        key = self.policy.item_key
        rollout = spec.rollout() if spec.rollout_mix > 0 and spec.rollout is not None else None
        search = make_search(
            self.sim,
            network_evaluator(self.policy),
            terminal,
            n_trees=len(chunk.starts),
            n_actions=self.n_actions,
            rng=rng,
            rollout=rollout,
            rollout_mix=spec.rollout_mix,
            **spec.search,
        )
        # as R2Zero in-process: the search's own self-play rule
        choose = search.selection.move_rule(rng, spec.temperature)
        moves: list[list[Move]] = [[] for _ in chunk.starts]

        def on_move(move: Move) -> None:
            moves[move.game].append(move)

        played = play_games(
            search,
            self.sim,
            chunk.starts,
            n_simulations=spec.n_simulations,
            choose=choose,
            add_noise=True,
            record=True,
            record_keys=() if key is None else (key,),
            on_move=on_move,
        )
        games = [_played_game(rec, moves[rec.game]) for rec in played.games]
        return PlayedChunk(
            chunk.seq,
            version,
            games,
            time.perf_counter() - t0,
            int(search.stats["simulations"]),
            float(search.stats["search_s"]),
            os.getpid(),
        )


def _played_game(rec: GameRecord, moves: list[Move]) -> GameRecord:
    infos = [m.info for m in moves]
    infos[-1] = rec.info  # the game's info is its last move's, as on_move sees it in-process
    return rec._replace(state=None, incumbent=None, rewards=[m.reward for m in moves], infos=infos)


def remote_worker_class() -> Any:
    """:class:`GameWorker` as a Ray actor class (one CPU each; imports Ray)."""
    ray = import_ray()
    return ray.remote(num_cpus=1)(GameWorker)

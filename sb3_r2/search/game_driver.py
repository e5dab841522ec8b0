"""One game driver: play a batch of games with a tree search, from start states to the end.

Self-play (:meth:`R2Zero._self_play <sb3_r2.r2zero.R2Zero>`), inference (:meth:`R2Zero.solve
<sb3_r2.r2zero.R2Zero.solve>`, ``sb3-r2 solve --method r2|mcts``) and the ablation all play their games through
:func:`play_games`. It keeps up to ``search.n_trees`` games in flight, searched in lockstep (one
:meth:`~sb3_r2.search.mcts.BatchedMCTS.search` call per move of all of them, so their leaves share network calls, as
in DeepMind's mctx), reuses each game's tree after its move, and starts the next game in the tree a finished game
freed until ``n_games`` games were started (the pool of AlphaZero-style self-play workers, here in one process).

The driver holds no algorithm state: everything it needs comes in as arguments (the search, which wraps the network
and the terminal-value rule, the simulator, the start states, a move chooser with its random generator) and
everything it learns goes out as plain :class:`GameRecord` values and hook calls. So, given the network weights, the
ranking threshold (the search's terminal values) and a seed, a worker process can run it and send its records back:
that is the seam for distributed self-play. What R2 does with a finished game (rank its return, store ``(s, pi, z)``
in the replay) is the caller's ``on_game`` hook, called the moment the game ends, because the ranking threshold it
moves is the one the games still in flight are searched against.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from sb3_r2.search.mcts import BatchedMCTS, SearchOutput
from sb3_r2.search.selection import MoveChooser, sample_visits, selected_action

__all__ = [
    "GameRecord",
    "Move",
    "MoveChooser",
    "Played",
    "most_visited",
    "play_games",
    "sample_visits",
    "selected_action",
    "trim",
]

class GameRecord(NamedTuple):
    """One finished game.

    The per-move lists (``observations``, ``masks``, ``policy_targets``) are filled only when :func:`play_games`
    records (``record=True``); entry ``t`` describes the state before move ``t``, cut after its last valid candidate
    (:func:`trim`), so ``observations[t]`` is ``(m_t, F)`` float32, ``masks[t]`` ``(m_t,)`` bool and
    ``policy_targets[t]`` ``(m_t,)`` float32 (the search's ``policy_target``; AlphaZero's ``pi``).

    :param game: the game's number in start order (its index in a list of start states).
    :param moves: the actions played, ``length`` of them.
    :param observations: per move, the candidate features ``obs["actions"]``.
    :param masks: per move, ``obs["action_mask"]``.
    :param policy_targets: per move, the policy target.
    :param episode_return: the sum of the game's rewards (the MDP return).
    :param length: the number of moves.
    :param info: the ``info`` of the last step (a copy; ``on_game`` may add to it).
    :param state: the simulator's final state.
    :param extras: per recorded observation key (``play_games(record_keys=...)``), per move, a copy of
        ``obs[key]`` (untrimmed); empty when none was asked for.
    :param incumbent: ``(return, final state)`` of the best complete game the search reached anywhere in its tree
        during this game, when the search tracks one (``track_incumbent``; Schadd et al. 2008), else ``None``.
    :param rewards: per move, its reward, and
    :param infos: per move, its step's ``info`` (the last one is ``info``): filled where the moves are counted after
        the game rather than as they are played (a self-play worker's records, :mod:`sb3_r2.common.distributed`),
        else empty. A worker's record has no final ``state`` (``None``): the learner never reads it.
    """

    game: int
    moves: list[int]
    observations: list[np.ndarray]
    masks: list[np.ndarray]
    policy_targets: list[np.ndarray]
    episode_return: float
    length: int
    info: dict[str, Any]
    state: Any
    extras: dict[str, list[np.ndarray]] = {}  # noqa: RUF012  (a default of the NamedTuple, never mutated)
    incumbent: tuple[float, Any] | None = None
    rewards: list[float] = []  # noqa: RUF012  (as extras)
    infos: list[dict[str, Any]] = []  # noqa: RUF012  (as extras)


class Move(NamedTuple):
    """One move just played, as ``on_move`` sees it.

    :param game: the game's number in start order.
    :param t: the move's index in its game.
    :param action: the action played.
    :param reward: its reward.
    :param done: whether it ended the game (``on_game`` has already run then).
    :param info: the step's ``info`` (a copy; the game's :attr:`GameRecord.info` when ``done``).
    """

    game: int
    t: int
    action: int
    reward: float
    done: bool
    info: dict[str, Any]


class Played(NamedTuple):
    """What :func:`play_games` returns.

    :param games: the finished games, in start order.
    :param stopped: a hook returned ``False``: the games in flight were dropped.
    """

    games: list[GameRecord]
    stopped: bool


def trim(mask: np.ndarray) -> int:
    """Number of candidate slots up to the last valid one (at least 1): the padding after it is not stored."""
    idx = np.flatnonzero(mask)
    return int(idx[-1]) + 1 if len(idx) else 1


def most_visited(out: SearchOutput, row: int, t: int) -> int:
    """The most visited root action (lowest index on ties)."""
    return int(out.visit_counts[row].argmax())


class _Game:
    """A game in flight in one tree: its number, state, observation, return and what it recorded."""

    __slots__ = ("game", "state", "obs", "ret", "moves", "observations", "masks", "pis", "extras")

    def __init__(self, game: int, state: Any, obs: Any, record_keys: Sequence[str] = ()) -> None:
        self.game, self.state, self.obs, self.ret = game, state, obs, 0.0
        self.extras: dict[str, list[np.ndarray]] = {key: [] for key in record_keys}
        self.moves: list[int] = []
        self.observations: list[np.ndarray] = []
        self.masks: list[np.ndarray] = []
        self.pis: list[np.ndarray] = []


def play_games(
    search: BatchedMCTS,
    simulator: Any,
    starts: Sequence[Any] | Callable[[], Any],
    *,
    n_simulations: int,
    choose: MoveChooser = selected_action,
    n_games: int | None = None,
    add_noise: bool = False,
    record: bool = False,
    on_move: Callable[[Move], bool | None] | None = None,
    on_game: Callable[[GameRecord], bool | None] | None = None,
    record_keys: Sequence[str] = (),
) -> Played:
    """Play games to the end with ``search``, up to ``search.n_trees`` of them at once in lockstep.

    Every move of a game: search its tree (``n_simulations`` more simulations; the tree keeps its sub-tree from the
    move before, :meth:`~sb3_r2.search.mcts.BatchedMCTS.reroot`), record the policy target, pick the move with
    ``choose``, step the simulator. When a game ends, ``on_game`` sees its record, then ``on_move`` its last move, and
    the next start (if fewer than ``n_games`` were started) takes over its tree.

    :param search: the search (:func:`~sb3_r2.search.mcts.make_search`); its trees are (re)set here.
    :param simulator: the search protocol's simulator (:func:`~sb3_r2.search.mcts.as_simulator`), the one the
        search steps; left in an unspecified state.
    :param starts: the games' start states (non-terminal simulator states), or a function that starts the next
        game and returns its state (self-play: ``simulator.reset()``, then its state), called when a tree is free.
    :param n_simulations: simulations per move.
    :param choose: the move chooser: :func:`selected_action` (default), :func:`most_visited`, or the search's
        self-play rule ``search.selection.move_rule(rng, temperature)`` (PUCT: :func:`sample_visits`).
    :param n_games: games to play (default: ``len(starts)``; required for a function).
    :param add_noise: the search's exploration (PUCT: Dirichlet root noise; Gumbel: Gumbel draws).
    :param record: fill the records' per-move observations, masks and policy targets (the observations must be
        candidate-set dicts with ``"actions"`` and ``"action_mask"``).
    :param on_move: called after every move; returning ``False`` stops.
    :param on_game: called when a game ends, before ``on_move`` of its last move; returning ``False`` stops.
    :param record_keys: with ``record``, further observation keys to record per move (:attr:`GameRecord.extras`),
        e.g. the ``"item_features"`` that :class:`~sb3_r2.r2zero.attention.AttentionSetPolicy` reads.
    :return: the finished games in start order, and whether a hook stopped the run.
    """
    if callable(starts):
        if n_games is None:
            raise ValueError("play_games: n_games is required when starts is a function")
        next_start = starts
    else:
        listed = list(starts)
        n_games = len(listed) if n_games is None else min(n_games, len(listed))
        it = iter(listed)

        def next_start() -> Any:
            return next(it)

    n_slots = min(search.n_trees, n_games)
    games: list[_Game | None] = [None] * n_slots
    done_games: list[GameRecord] = []
    started = 0

    def start(i: int) -> None:
        nonlocal started
        state = next_start()
        obs = None
        if record:
            simulator.set_state(state)
            obs = simulator.observe()
        games[i] = _Game(started, state, obs, record_keys if record else ())
        started += 1

    for i in range(n_slots):
        start(i)
    search.set_roots(list(range(n_slots)), [g.state for g in games], None)
    while any(g is not None for g in games):
        trees = [i for i, g in enumerate(games) if g is not None]
        out = search.search(trees, n_simulations, add_noise=add_noise)
        fresh: list[int] = []
        for row, i in enumerate(trees):
            g = games[i]
            t = len(g.moves)
            if record:
                mask = np.asarray(g.obs["action_mask"], dtype=bool)
                m = trim(mask)
                g.observations.append(np.array(g.obs["actions"][:m], dtype=np.float32))  # a copy: frees the padded obs
                g.masks.append(mask[:m].copy())
                g.pis.append(out.policy_target[row, :m].astype(np.float32))
                for key, rows in g.extras.items():
                    rows.append(np.array(g.obs[key], dtype=np.float32))
            action = choose(out, row, t)
            simulator.set_state(g.state)
            obs, reward, terminated, truncated, info = simulator.step(action)
            g.ret += float(reward)
            g.moves.append(action)
            g.state = simulator.get_state()
            if record:
                g.obs = obs
            done = bool(terminated or truncated)
            info = dict(info)
            if done:
                inc = search.take_incumbent(i) if getattr(search, "track_incumbent", False) else None
                rec = GameRecord(g.game, g.moves, g.observations, g.masks, g.pis, g.ret, t + 1, info, g.state, g.extras, inc)
                done_games.append(rec)
                if on_game is not None and on_game(rec) is False:
                    return Played(sorted(done_games, key=lambda r: r.game), True)
            if on_move is not None and on_move(Move(g.game, t, action, float(reward), done, info)) is False:
                return Played(sorted(done_games, key=lambda r: r.game), True)
            if done:
                games[i] = None
                search.clear(i)
                if started < n_games:
                    start(i)
                    fresh.append(i)
            elif not search.reroot(i, action):
                fresh.append(i)
        if fresh:
            search.set_roots(fresh, [games[i].state for i in fresh], [games[i].ret for i in fresh])
    return Played(sorted(done_games, key=lambda r: r.game), False)

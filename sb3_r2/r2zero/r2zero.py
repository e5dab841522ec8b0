"""R2Zero: the Ranked Reward algorithm of the R2 paper (Algorithm 1) as a Stable-Baselines3 algorithm.

Each iteration plays ``episodes_per_iteration`` games with MCTS guided by the network (``n_parallel_games``
games searched in lockstep, one network call per simulation wave), reshapes each game's MDP return to
``z = ±1`` with the shared ranked-reward buffer (eq. 2, :class:`~sb3_r2.common.ranked_reward.RankedRewardBuffer`),
stores ``(s, pi, z)`` for every move in the replay ``D`` (the last ``replay_games`` games), then takes
``gradient_steps`` Adam steps on mini-batches drawn uniformly from ``D``: cross-entropy of the policy to
``pi`` and mean squared error of the value to ``z``.

This module holds the self-play and training loop; inference (``predict``, ``solve``) is mixed in from
:mod:`sb3_r2.r2zero.solving`, saving and loading from :mod:`sb3_r2.r2zero.persistence`.
"""

from __future__ import annotations

import io
import pathlib
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from torch.nn import functional as F

from sb3_r2.common.random_state import torch_threads
from sb3_r2.common.ranked_reward import RankedRewardBuffer
from sb3_r2.common.ranked_reward_checks import RankedRewardWatch
from sb3_r2.r2zero.attention import AttentionSetPolicy
from sb3_r2.r2zero.config import DEFAULTS, R2ZeroConfig, R2ZeroSettings, config_fields
from sb3_r2.r2zero.game_replay import GameReplay
from sb3_r2.r2zero.lever_plumbing import R2ZeroLevers
from sb3_r2.r2zero.model_info import trained_on_from_env
from sb3_r2.r2zero.persistence import R2ZeroPersistence
from sb3_r2.r2zero.policies import SetPolicy
from sb3_r2.r2zero.search_plumbing import R2ZeroSearchPlumbing
from sb3_r2.r2zero.selfplay import R2ZeroSelfPlay
from sb3_r2.r2zero.solving import R2ZeroSolving
from sb3_r2.r2zero.tsp_attention import TSPAttentionPolicy
from sb3_r2.search.mcts import BatchedMCTS, as_simulator

__all__ = ["GameReplay", "R2Zero"]

SelfR2Zero = TypeVar("SelfR2Zero", bound="R2Zero")


def _check_single_env(env: Any) -> None:
    """One env: R2Zero plays its ``n_parallel_games`` games itself, on one simulator (SB3's own error says less)."""
    n = getattr(env, "num_envs", 1) if isinstance(env, VecEnv) else 1
    if n > 1:
        raise ValueError(
            f"R2Zero takes one env, got a VecEnv of {n}: it plays n_parallel_games games itself, searched in lockstep "
            f"on one simulator; pass a single env and set R2Zero(..., n_parallel_games={n}) (or more) instead"
        )


class R2Zero(
    R2ZeroSettings, R2ZeroSelfPlay, R2ZeroLevers, R2ZeroSearchPlumbing, R2ZeroPersistence, R2ZeroSolving, BaseAlgorithm
):
    """Ranked Reward (R2) self-play with MCTS (Laterre et al. 2018, Algorithm 1).

    :param policy: ``"SetPolicy"`` (the paper's network, sec. 4.2, the default everywhere), ``"AttentionSetPolicy"``
        (:class:`~sb3_r2.r2zero.attention.AttentionSetPolicy`: candidates attend to the unplaced items),
        ``"TSPAttentionPolicy"`` (:class:`~sb3_r2.r2zero.tsp_attention.TSPAttentionPolicy`: Kool et al. 2019's
        encoder over all cities, for ``TSP-v0``) or a :class:`~sb3_r2.r2zero.policies.SetPolicy` subclass.
    :param env: a searchable env (``get_state``/``set_state``, :mod:`sb3_r2.common.protocol`) with a
        candidate-set ``Dict`` observation, e.g. ``BinPack2D-v0``; an env id string is made with
        ``gymnasium.make``. Other small ``Discrete`` envs are searched through deep copies. One env, not a
        ``VecEnv`` of several: R2Zero plays ``n_parallel_games`` games itself. Self-play and :meth:`solve` step
        a searchable env's ``env.unwrapped`` (the search stores and restores its states): a ``TimeLimit`` is
        honoured (its step count is part of the search state, a state at the limit is terminal); ``Monitor``,
        ``OrderEnforcing``, ``PassiveEnvChecker`` and ``RecordEpisodeStatistics`` change nothing the search sees;
        every other wrapper (``TransformReward``, ``RankedRewardWrapper`` ...) is bypassed, with one
        :class:`~sb3_r2.search.search_wrappers.BypassedWrapperWarning` naming it.
    :param learning_rate: Adam learning rate, a float or a schedule of the remaining progress (sec. 5:
        "trained by gradient descent (Adam)"; the rate is not given in the paper).
    :param episodes_per_iteration: games ``M`` per iteration (sec. 5: 50).
    :param reward_buffer_size: size of the ranked-reward buffer ``B`` (sec. 5: 250).
    :param percentile: ``alpha`` of eq. 2 (sec. 5.1: 75 is best on 10 items); ``None``: Rank-Free (the
        value target is the raw MDP return).
    :param max_reward: a return ``>=`` this always ranks ``+1`` (eq. 2's ``r = 1``: the paper's rewards
        ``C*/C`` are at most 1); ``None``: no such rule.
    :param n_simulations: MCTS simulations ``S`` per move (sec. 5: 300).
    :param replay_games: ``D`` holds the moves of this many most recent games (sec. 5: 500).
    :param batch_size: mini-batch size ``b`` (sec. 5: 32).
    :param gradient_steps: optimisation steps ``J`` per iteration (sec. 5: 50).
    :param c_puct: PUCT exploration constant (AlphaZero's search; not given in the paper).
    :param dirichlet_alpha: concentration of the root Dirichlet noise (AlphaZero; not in the paper).
    :param dirichlet_fraction: weight of the root noise, ``0`` disables it.
    :param temperature: moves are sampled from ``pi ∝ N^(1/temperature)`` (Algorithm 1: "sample
        ``a_t ~ pi``", i.e. 1); a float or a function of the move index ``t``; ``0`` plays the most visited.
    :param n_parallel_games: games searched in lockstep (their leaves share one network call).
    :param search: the tree search, in self-play and in :meth:`solve`: ``"puct"`` (AlphaZero's PUCT, as the paper),
        or ``"gumbel"``, Gumbel AlphaZero (Danihelka et al., "Policy improvement by planning with Gumbel", ICLR
        2022): Gumbel-top-k sampling of ``max_considered_actions`` root actions, sequential halving over them, and
        the policy target ``softmax(logits + sigma(completed q))``, which improves the policy even with few
        simulations. Gumbel self-play plays the search's choice (the Gumbel draw is its exploration; ``temperature``,
        ``dirichlet_alpha`` and ``dirichlet_fraction`` are not used).
    :param max_considered_actions: Gumbel's ``m``, the root actions sampled without replacement (the paper and
        mctx: 16); unused with PUCT.
    :param gumbel_scale: scale of the Gumbel(0, 1) draws in self-play (mctx's ``gumbel_scale``, 1); ``0`` gives a
        deterministic self-play. Inference never draws them. Unused with PUCT.
    :param value_loss_coef: weight of the value loss.
    :param n_threads: torch CPU threads while :meth:`learn` and :meth:`solve` run (set for the call, the
        previous count restored after). The default 1 makes the network's floating-point sums, and so the
        games and packings of a seed, the same on every machine whatever its core count (and the small
        batches gain nothing from more threads); ``None`` keeps torch's current setting.
    :param n_workers: Ray actors playing the self-play games in chunks of ``n_parallel_games``, ranked here against
        the one buffer (:mod:`sb3_r2.r2zero.distributed_selfplay`, ``pip install 'sb3-r2[ray]'``); ``0``: in-process.
    :param ray_address: with workers: ``None`` a local Ray (or the initialised one), ``"auto"``/``"ray://..."`` a cluster.
    :param async_selfplay: workers play the next iterations' games while the learner trains (timing-dependent).
    :param max_policy_lag: with ``async_selfplay``, the iterations a game's weights may lag the learner's.
    :param chunk_games: with workers, the games of one chunk (one worker's lockstep batch; at most
        ``n_parallel_games``): the chunks depend on it and not on ``n_workers``, so the games are the same with 1 or
        N workers; the default 25 cuts the 50 games of an iteration into two chunks, one per core of a 2-core machine.
    :param selfplay_rollout_mix: expert self-play (expert iteration, Anthony et al. 2017): ``lambda`` of AlphaGo's leaf
        value ``(1 - lambda) v + lambda z`` in the self-play search, ``z`` the ranked return of one extreme-point greedy
        roll-out (as :meth:`solve`'s ``rollout_mix``; bin packing only); the policy target stays the root visit
        distribution and the value target the ranked outcome of the game played. ``0``: the network alone.
    :param selfplay_incumbent: expert self-play: the self-play search tracks its incumbent (the best complete
        packing it reached anywhere, or the best roll-out completion), and the ranked-reward buffer ``B`` holds that
        return for each game instead of the played one: the threshold is computed on what the expert found, and the
        played game is ranked against it (bin packing only). ``False``: ``B`` holds the played returns (the paper).
    :param mirror_augment: add to ``D`` every game's states mirrored in x (3D: in x, in y, in both) inside their
        extents, with the env's candidates of the mirrored packing and the game's ``z``
        (:func:`~sb3_r2.r2zero.selfplay_levers.mirrored_moves`; bin packing only). The policy target is the visit
        distribution carried to the mirrored moves where at least half of it carries (the env's candidates are tight
        towards the origin, so most moves have no image among the mirrored state's), else a search of
        ``reanalyse_simulations`` from the mirrored state guided by the network of the moment.
    :param self_competition: rank each game against the return of the network's own greedy play of the same
        instance (the R2 paper's sec. 6.1 proposal; Pirnay & Grimm, ICLR 2023), with the network frozen for the
        iteration, instead of the buffer's percentile (ties: the buffer's coin; ``max_reward`` still ranks +1). The
        buffer still records the played returns, and the search's terminal values still rank against its threshold.
    :param reanalyse_fraction: MuZero Reanalyse (Schrittwieser et al. 2021): this share of every mini-batch (its first
        ``round(fraction * batch_size)`` samples) gets its policy target recomputed before the step, by a search of
        ``reanalyse_simulations`` simulations from the sample's state guided by the current network (no noise); the
        value target stays the game's ``z``. Only states of games played in this process are reanalysed (``D``'s
        file holds no states): games loaded with :meth:`load_replay_buffer` keep their targets.
    :param reanalyse_simulations: simulations per reanalysed state.
    :param selfplay_rollout: with ``selfplay_rollout_mix > 0``, a function of no argument returning a fresh roll-out
        policy (:class:`~sb3_r2.search.leaf_mixing.Rollout`), called once per iteration, e.g.
        ``functools.partial(sb3_r2.baselines.rollouts.make_rollout, "ep", dim, support=True)``: the algorithm knows no
        problem's heuristics. Not saved with the model (give it again to :meth:`load`; ``sb3-r2 train`` gives ep's).
    :param stats_window_size: episodes averaged in the ``rollout/`` logs.
    :param tensorboard_log: tensorboard log folder (``None``: none).
    :param policy_kwargs: extra arguments of the policy (``embed_dim``, ``n_layers``, ``head_dim``,
        ``optimizer_kwargs`` ...).
    :param verbose: 0 quiet, 1 logs, 2 debug.
    :param seed: seed of torch, numpy, the env, the tie coin and the search noise.
    :param device: ``"auto"`` (CUDA if present), ``"cpu"`` or ``"cuda"``.
    :param _init_setup_model: build the network at construction (``load`` passes ``False``).

    The settings above but ``learning_rate`` (SB3's attribute) are read-only properties of the model's
    :class:`~sb3_r2.r2zero.config.R2ZeroConfig` (:attr:`config`, :class:`~sb3_r2.r2zero.config.R2ZeroSettings`);
    ``R2Zero.load(path, n_workers=...)`` sets one on loading.

    :ivar trained_on: what the env generates, ``{"problem", "dim", "n_items", "side"}`` (``None`` where the env
        does not say; :mod:`sb3_r2.r2zero.model_info`), saved with the model; read by the shipped models' choice.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "SetPolicy": SetPolicy,
        "AttentionSetPolicy": AttentionSetPolicy,
        "TSPAttentionPolicy": TSPAttentionPolicy,
    }
    policy: SetPolicy

    def __init__(
        self,
        policy: str | type[SetPolicy],
        env: GymEnv | str | None,
        *,
        learning_rate: float | Schedule = DEFAULTS.learning_rate,
        episodes_per_iteration: int = DEFAULTS.episodes_per_iteration,
        reward_buffer_size: int = DEFAULTS.reward_buffer_size,
        percentile: float | None = DEFAULTS.percentile,
        max_reward: float | None = DEFAULTS.max_reward,
        n_simulations: int = DEFAULTS.n_simulations,
        replay_games: int = DEFAULTS.replay_games,
        batch_size: int = DEFAULTS.batch_size,
        gradient_steps: int = DEFAULTS.gradient_steps,
        c_puct: float = DEFAULTS.c_puct,
        dirichlet_alpha: float = DEFAULTS.dirichlet_alpha,
        dirichlet_fraction: float = DEFAULTS.dirichlet_fraction,
        temperature: float | Callable[[int], float] = DEFAULTS.temperature,
        n_parallel_games: int = DEFAULTS.n_parallel_games,
        value_loss_coef: float = DEFAULTS.value_loss_coef,
        search: str = DEFAULTS.search,
        max_considered_actions: int = DEFAULTS.max_considered_actions,
        gumbel_scale: float = DEFAULTS.gumbel_scale,
        n_threads: int | None = DEFAULTS.n_threads,
        n_workers: int = DEFAULTS.n_workers,
        ray_address: str | None = DEFAULTS.ray_address,
        async_selfplay: bool = DEFAULTS.async_selfplay,
        max_policy_lag: int = DEFAULTS.max_policy_lag,
        chunk_games: int = DEFAULTS.chunk_games,
        selfplay_rollout_mix: float = DEFAULTS.selfplay_rollout_mix,
        selfplay_incumbent: bool = DEFAULTS.selfplay_incumbent,
        mirror_augment: bool = DEFAULTS.mirror_augment,
        self_competition: bool = DEFAULTS.self_competition,
        reanalyse_fraction: float = DEFAULTS.reanalyse_fraction,
        reanalyse_simulations: int = DEFAULTS.reanalyse_simulations,
        selfplay_rollout: Callable[[], Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        _check_single_env(env)
        super().__init__(
            policy,
            env,
            learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=False,
            seed=seed,
        )
        if env is not None and not isinstance(self.action_space, spaces.Discrete):
            raise ValueError(f"R2Zero needs a Discrete action space, got {self.action_space}")
        given = locals()  # the settings as passed: each is checked (and normalised) by its one check in R2ZeroConfig
        config = R2ZeroConfig(**{f.name: given[f.name] for f in config_fields()})
        if config.self_competition and config.percentile is None:
            raise ValueError("self_competition ranks each game as +1 or -1: it needs a percentile (not Rank-Free)")
        if config.selfplay_incumbent and config.n_workers > 0:
            raise ValueError("selfplay_incumbent is in-process only (n_workers=0): workers do not return incumbents")
        self._config = config  # the settings' read-only properties read it (R2ZeroSettings)
        # what the model is trained on (sb3_r2.r2zero.model_info), saved with it: the shipped models' catalogue reads it
        self.trained_on: dict[str, Any] = trained_on_from_env(self.env if env is not None else None)
        # the TSP env's terminal reward kind ("length" or "nn_ratio"): ranked thresholds are in its units, so solve's
        # TSP env for coordinate arrays is built with it (issue 17; to move into the trained_on metadata, issue 16)
        base = getattr(self.env.envs[0], "unwrapped", None) if isinstance(self.env, DummyVecEnv) else None
        if isinstance(getattr(base, "reward", None), str):
            self.env_reward = base.reward
        self._reward_buffer_state: dict[str, Any] | None = None
        # random states at the last iteration boundary (JSON-able, saved with the model), see learn()
        self._resume_state: dict[str, Any] | None = None
        self._iteration = 0
        self._last_win_rate = float("nan")
        self._last_threshold = float("nan")
        self._sims_per_second = float("nan")
        self._selfplay_stats: dict[str, float] = {}
        self._collector: Any = None  # the Ray workers while learn() runs with n_workers > 0
        self._aux_env: Any = None  # a copy of the env for the levers' replays, so the games' simulator is never moved
        self.selfplay_rollout = selfplay_rollout
        self._lever_stats: list[float] = []  # mirror_augment: the visit mass carried to the mirrors, per sample
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ set-up
    def _setup_model(self) -> None:
        self._adopt_loaded_settings()  # SB3's load has just written the file's settings into __dict__
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs)
        self.policy = self.policy.to(self.device)
        self.policy.set_training_mode(False)
        self.reward_buffer = RankedRewardBuffer(
            self.reward_buffer_size, self.percentile, self.max_reward, seed=None if self.seed is None else [self.seed, 0x5232]
        )
        if self._reward_buffer_state is not None:
            self.reward_buffer.set_state(self._reward_buffer_state)
        self.replay_buffer = GameReplay(self.replay_games)
        self._ranked_watch = RankedRewardWatch(type(self).__name__, "Monitor")
        # reanalyse: the states of each game of D played in this process, one per sample (None: no state), newest last
        self._replay_states: deque[list[Any]] = deque(maxlen=self.replay_games)
        self._rng = np.random.default_rng(self.seed)
        self._search: BatchedMCTS | None = None
        self._sim: Any = None
        # a loaded model's random states, applied when learn() continues its run (reset_num_timesteps=False)
        self._pending_resume = self._resume_state

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Sequence[str] | None = None,
        include: Sequence[str] | None = None,
    ) -> None:
        """Save policy, optimiser, settings and the ranked-reward buffer (not ``D``: :meth:`save_replay_buffer`).

        The file is an SB3 zip, and it also describes in plain JSON every value SB3 pickles, so that
        :meth:`load` reads it without unpickling anything. A path is written atomically (a temporary file
        in the same folder, then ``os.replace``): an interrupted save leaves the previous file whole. As in
        SB3, a path without a suffix gets ``.zip``.
        """
        self._save_safely(path, exclude, include)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        _check_single_env(env)
        super().set_env(env, force_reset)
        self._sim = None  # the next learn() searches the new env

    def _game_simulator(self) -> Any:
        if self.env is None:
            raise RuntimeError("R2Zero.learn() needs an env: pass one to R2Zero(...) or R2Zero.load(path, env=...)")
        if not isinstance(self.env, DummyVecEnv):
            raise TypeError(f"R2Zero plays its games itself and needs a single-env DummyVecEnv, got {type(self.env).__name__}")
        if self._sim is None:
            self._sim = as_simulator(self.env.envs[0])
        return self._sim

    # ------------------------------------------------------------------ learning
    def learn(
        self: SelfR2Zero,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "R2Zero",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfR2Zero:
        """Run Algorithm 1 until ``total_timesteps`` moves have been played (whole iterations).

        A ``KeyboardInterrupt`` stops at once and is re-raised; the model stays usable (and savable): the
        network holds the last completed update and the unfinished games are dropped.

        Resuming: after every iteration the model records its random states (:attr:`_resume_state`: the
        move sampling and search noise, torch's generator, the env's instance generator). A model saved at
        an iteration boundary (every save after ``learn`` returned normally, or a checkpoint from
        :class:`~sb3_r2.common.checkpoint.IterationCheckpoint`), loaded, given its replay ``D``
        (:meth:`load_replay_buffer`) and trained on with ``reset_num_timesteps=False`` continues exactly as
        the uninterrupted run (the same parameters after the same iterations). A model saved in the middle
        of an iteration (an interrupt, a callback that stopped training) resumes from the states of the
        iteration before, with that iteration's finished games already in ``B`` and ``D``.

        :param total_timesteps: env steps (moves actually played) to train for.
        :param callback: SB3 callback(s): ``on_step`` after every move with ``dones``/``infos`` in
            ``locals``, ``on_rollout_start``/``on_rollout_end`` around each iteration's self-play.
        :param log_interval: dump the logs every this many iterations.
        :param tb_log_name: tensorboard run name.
        :param reset_num_timesteps: start counting from 0.
        :param progress_bar: show a progress bar (tqdm and rich).
        """
        sim = self._game_simulator()
        with torch_threads(self.n_threads):
            total_timesteps, callback = self._setup_learn(
                total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
            )
            # after _setup_learn: its env.reset() (seeded again by load) must not move the restored generator
            pending, self._pending_resume = self._pending_resume, None
            if pending is not None and not reset_num_timesteps:
                self._set_resume_state(pending)
            callback.on_training_start(locals(), globals())
            try:
                while self.num_timesteps < total_timesteps:
                    if not self._self_play(sim, callback):
                        break
                    self._iteration += 1
                    self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                    self.train()
                    self._resume_state = self._get_resume_state()
                    if log_interval and self._iteration % log_interval == 0:
                        self.dump_logs()
            finally:
                self.policy.set_training_mode(False)
                self._search = None
                if self._collector is not None:  # Ctrl-C included: no worker outlives learn()
                    self._collector.shutdown()
                    self._collector = None
                callback.on_training_end()
        return self

    def train(self) -> None:
        """``gradient_steps`` Adam steps on uniform mini-batches of ``D`` (Algorithm 1, last loop)."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        samples = self.replay_buffer.flat()
        if not samples or self.gradient_steps == 0:
            self.policy.set_training_mode(False)
            return
        pol, val, ent = [], [], []
        n_re = round(self.reanalyse_fraction * self.batch_size)
        states = self._flat_states(len(samples)) if n_re else []
        for _ in range(self.gradient_steps):
            idx = self._rng.integers(len(samples), size=self.batch_size)
            batch = [samples[j] for j in idx]
            batch = self._reanalysed(batch, idx, states, n_re)
            actions, mask, pi, z, *items = (th.as_tensor(x, device=self.device) for x in GameReplay.collate(batch))
            logits, value = self.policy.forward_candidates(actions, mask, items[0] if items else None)
            logp = th.log_softmax(logits, dim=-1)
            policy_loss = -th.where(mask, pi * logp, th.zeros_like(logp)).sum(dim=-1).mean()
            value_loss = F.mse_loss(value, z)
            loss = policy_loss + self.value_loss_coef * value_loss
            self.policy.optimizer.zero_grad()
            loss.backward()
            self.policy.optimizer.step()
            with th.no_grad():
                entropy = -th.where(mask, logp.exp() * logp, th.zeros_like(logp)).sum(dim=-1).mean()
            pol.append(policy_loss.item())
            val.append(value_loss.item())
            ent.append(entropy.item())
        self._n_updates += self.gradient_steps
        self.policy.set_training_mode(False)
        self.logger.record("train/policy_loss", float(np.mean(pol)))
        self.logger.record("train/value_loss", float(np.mean(val)))
        self.logger.record("train/entropy", float(np.mean(ent)))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/replay_moves", len(samples))

    def dump_logs(self) -> None:
        """Record the ``rollout/``, ``r2/`` and ``time/`` keys and write all logs at ``num_timesteps``."""
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        self.logger.record("time/iterations", self._iteration, exclude="tensorboard")
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))
        if self.ep_success_buffer:  # SB3's and MaskablePPO's key; on bin packing, success is an optimal packing
            self.logger.record("rollout/success_rate", safe_mean(list(self.ep_success_buffer)))
        self.logger.record("r2/threshold", self._last_threshold)
        self.logger.record("r2/win_rate", self._last_win_rate)
        self.logger.record("time/fps", fps)
        self.logger.record("time/simulations_per_second", self._sims_per_second)
        for key, value in self._selfplay_stats.items():  # games/s; with workers their utilisation, policy lag
            self.logger.record(key, value)
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

"""Ranked rewards (R2 paper, sec. 4.1, eq. 2 and Algorithm 1) as a reusable buffer and as env wrappers.

R2 turns a single-player episodic task into a game against the agent's own recent past: the raw MDP
return ``r`` of every finished episode is stored in a size-limited FIFO buffer ``B`` and reshaped to a
ranked reward ``z`` in ``{-1, +1}`` by comparing it with the threshold ``r_alpha`` of ``B``::

    z = +1                 if r > r_alpha  or  r >= max_reward
    z = -1                 if r < r_alpha
    z = fair coin (+-1)    if r == r_alpha and r < max_reward

Algorithm 1's order is kept: store ``r`` in ``B`` first, then compute ``r_alpha`` over ``B`` (which then
includes ``r``), then reshape.

**Threshold rule.** With the ``n`` buffer values sorted ascending as ``v[0] <= ... <= v[n-1]``,
``r_alpha = v[k]`` with ``k = floor(alpha * (n - 1) / 100 + 1/2)``: the value at the sorted position
nearest to the alpha-th percentile position, halves rounded up. It is always a value in the buffer
(the paper: "the MDP reward value closest to the 75th percentile"). This equals
``np.percentile(values, alpha, method="nearest")`` except when ``alpha * (n - 1) / 100`` is exactly
half-way between two positions, where numpy rounds half to even and we always round up (the stricter
threshold). Ranking only uses the order of the values, so any monotone change of the raw reward gives
the same ranked rewards.

**Tie coin.** Ties are broken by the buffer's own seeded :class:`numpy.random.Generator`, so runs are
reproducible and :meth:`RankedRewardBuffer.get_state` / :meth:`RankedRewardBuffer.set_state` resume
the exact coin sequence. In the wrappers, ``seed=None`` means: seed the coin from the first seed the
env is given (``reset(seed=...)``, or ``VecEnv.seed()`` as SB3 algorithms call it); later seeds leave
the coin alone, so resetting to the same seed every episode does not replay the same coin flip.

**Logging.** Put SB3's ``Monitor`` *inside* the wrapper, so that ``rollout/ep_rew_mean`` reports the raw
MDP return and not the ranked ``+-1``::

    env = RankedRewardWrapper(Monitor(gym.make("sb3_r2:BinPack2D-v0")), max_reward=1.0)
    venv = VecRankedReward(VecMonitor(DummyVecEnv([...])), max_reward=1.0)  # one buffer for all envs

Without a ``Monitor`` inside, SB3 algorithms add one *outside* and log the mean ranked reward instead; gymnasium's
``RecordEpisodeStatistics`` inside does not stop that (SB3 looks for its own ``Monitor`` only).
``make_vec_env(env_id, wrapper_class=RankedRewardWrapper)`` already gives the right order (``Monitor``
first), but with one buffer per sub-env; :class:`VecRankedReward` keeps one buffer for the agent, as in
the paper.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn, VecEnvWrapper

from sb3_r2.common.monitor_rows import env_monitors
from sb3_r2.common.ranked_reward_checks import RankedRewardWatch
from sb3_r2.common.validation import int_at_least, percentile_or_none

__all__ = ["RankedRewardBuffer", "RankedRewardWrapper", "VecRankedReward", "nearest_rank_index", "ranked_values"]

# mixed into seeds taken from env resets, so the coin stream differs from the env's own RNG stream
_COIN_SALT = 0x5232


def _finite(value: SupportsFloat, what: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a real number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return out


def nearest_rank_index(percentile: float, n: int) -> int:
    """Sorted position of the threshold among ``n`` values: ``floor(percentile * (n - 1) / 100 + 1/2)``.

    :param percentile: ``0 < percentile < 100``.
    :param n: number of values, ``n >= 1``.
    :return: an index in ``[0, n - 1]``.
    """
    # multiply before dividing: 90 * 4 / 100 is exactly 3.6, while 0.9 * 4 is not exactly representable
    return min(n - 1, math.floor(percentile * (n - 1) / 100.0 + 0.5))


def ranked_values(returns: np.ndarray, *, threshold: float, max_reward: float | None = None, tie: float = 0.0) -> np.ndarray:
    """Eq. 2 of the paper over an array, for use inside search (the terminal-value function of R2's tree search).

    :param returns: raw MDP returns, any shape.
    :param threshold: ``r_alpha``; NaN means Rank-Free and returns ``returns`` unchanged (as float64).
    :param max_reward: returns ``>=`` this are ``+1`` (eq. 2's ``r = 1``); ``None``: no such rule.
    :param tie: value of a return equal to the threshold. Training targets draw a fair coin there;
        inside search we use its expectation, ``0``, so that the search is deterministic and consumes no
        randomness.
    :return: float64 array of the same shape, in ``{-1, tie, +1}``.
    """
    r = np.asarray(returns, dtype=np.float64)
    if np.isnan(threshold):
        return r.copy()
    z = np.where(r > threshold, 1.0, np.where(r < threshold, -1.0, tie))
    if max_reward is not None:
        z = np.where(r >= max_reward, 1.0, z)
    return z


class RankedRewardBuffer:
    """Size-limited FIFO buffer ``B`` of raw episode returns and the ranking of eq. 2.

    :param buffer_size: how many recent returns are kept (the paper uses 250); older ones are forgotten.
    :param percentile: alpha, ``0 < alpha < 100`` (the paper's best is 75). ``None`` disables ranking
        (the paper's Rank-Free ablation): :meth:`rank` returns the raw value and the threshold is NaN.
    :param max_reward: a return ``>=`` this always ranks ``+1`` (eq. 2's ``r = 1`` case: an optimal
        solution must not lose a coin flip). ``None``: no such value; ties always go to the coin.
    :param seed: seed of the tie-breaking coin (anything :func:`numpy.random.default_rng` accepts).
    """

    def __init__(
        self,
        buffer_size: int = 250,
        percentile: float | None = 75.0,
        max_reward: float | None = None,
        seed: int | None = None,
    ) -> None:
        self._buffer_size = int_at_least(buffer_size, 1, "buffer_size")
        self._percentile = percentile_or_none(percentile)
        self._max_reward = None if max_reward is None else _finite(max_reward, "max_reward")
        self._values: deque[float] = deque(maxlen=self._buffer_size)
        self._rng = np.random.default_rng(seed)
        self._threshold: float | None = None  # cached until the contents change

    @property
    def buffer_size(self) -> int:
        """Capacity of the buffer."""
        return self._buffer_size

    @property
    def percentile(self) -> float | None:
        """alpha, or ``None`` for Rank-Free."""
        return self._percentile

    @property
    def max_reward(self) -> float | None:
        """Returns at or above this always rank ``+1``."""
        return self._max_reward

    @property
    def values(self) -> np.ndarray:
        """Copy of the buffer contents, oldest first, float64."""
        return np.array(self._values, dtype=np.float64)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(buffer_size={self._buffer_size}, percentile={self._percentile}, "
            f"max_reward={self._max_reward}, len={len(self)})"
        )

    def reseed(self, seed: int | None) -> None:
        """Restart the tie-breaking coin from ``seed`` (the contents are kept)."""
        self._rng = np.random.default_rng(seed)

    def add(self, value: float) -> None:
        """Store one raw episode return (the oldest is dropped when the buffer is full).

        :param value: a finite real number.
        """
        self._values.append(_finite(value, "value"))
        self._threshold = None

    def threshold(self) -> float:
        """``r_alpha`` of the current contents: sorted ``values[floor(alpha * (n - 1) / 100 + 1/2)]``.

        :return: a value that is in the buffer; NaN when ``percentile`` is ``None``.
        :raises ValueError: if the buffer is empty.
        """
        if self._percentile is None:
            return math.nan
        if not self._values:
            raise ValueError("the ranked-reward buffer is empty: add() at least one episode return before threshold()")
        if self._threshold is None:
            k = nearest_rank_index(self._percentile, len(self._values))
            self._threshold = float(np.partition(np.fromiter(self._values, np.float64, len(self._values)), k)[k])
        return self._threshold

    def rank(self, value: float, *, threshold: float | None = None) -> float:
        """Ranked reward ``z`` of ``value`` (eq. 2); the buffer contents are not changed.

        :param value: a raw episode return.
        :param threshold: compare with this instead of :meth:`threshold` (e.g. one computed earlier, so that
            tree search can rank many leaves against one threshold).
        :return: ``+1.0`` or ``-1.0`` (a tie draws the coin); ``value`` itself when ``percentile`` is ``None``.
        :raises ValueError: if a threshold is needed and the buffer is empty.
        """
        value = _finite(value, "value")
        if self._percentile is None:
            return value
        if self._max_reward is not None and value >= self._max_reward:
            return 1.0
        thr = self.threshold() if threshold is None else _finite(threshold, "threshold")
        if value > thr:
            return 1.0
        if value < thr:
            return -1.0
        return 1.0 if self._rng.integers(2) else -1.0

    def add_and_rank(self, value: float) -> tuple[float, float]:
        """Algorithm 1: store ``value`` in ``B``, compute ``r_alpha`` over ``B``, reshape ``value``.

        :param value: a raw episode return.
        :return: ``(z, r_alpha)``; with ``percentile=None``, ``(value, nan)``.
        """
        self.add(value)
        thr = self.threshold()
        return self.rank(value, threshold=thr), thr

    def get_state(self) -> dict[str, Any]:
        """Picklable snapshot: contents, coin state and (for information) the configuration."""
        return {
            "values": self.values,
            "rng_state": self._rng.bit_generator.state,
            "buffer_size": self._buffer_size,
            "percentile": self._percentile,
            "max_reward": self._max_reward,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore contents and coin state from :meth:`get_state`.

        The configuration of ``self`` is kept (so a buffer can be resumed with another percentile); when
        ``state`` holds more values than ``buffer_size``, the newest ones are kept.

        :param state: a dict from :meth:`get_state`.
        """
        try:
            raw_values, rng_state = state["values"], state["rng_state"]
        except (KeyError, TypeError):
            raise ValueError("state must be a RankedRewardBuffer.get_state() dict with 'values' and 'rng_state'") from None
        values = np.asarray(raw_values, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(values)):
            raise ValueError("state['values'] must be finite")
        try:
            bit_generator = getattr(np.random, rng_state["bit_generator"])()
            bit_generator.state = rng_state
        except (AttributeError, KeyError, TypeError, ValueError) as e:
            raise ValueError(f"state['rng_state'] is not a numpy bit generator state: {e}") from None
        self._values = deque(values.tolist(), maxlen=self._buffer_size)
        self._rng = np.random.Generator(bit_generator)
        self._threshold = None


class RankedRewardWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace an episodic env's reward by the ranked reward of its episode return.

    Every step's reward is ``0.0`` except the last one of an episode, which is ``z`` (``+-1``, or the
    raw return with ``percentile=None``). ``info`` gets ``raw_reward`` on every step and ``raw_return``,
    ``rank_threshold`` and ``ranked_reward`` on the last one. An episode abandoned by ``reset()`` before
    it ends is not ranked. Put SB3's ``Monitor`` inside this wrapper to log raw returns (module docstring; gymnasium's
    ``RecordEpisodeStatistics`` is no substitute: SB3 adds its ``Monitor`` outside all the same).
    Misuse gets one warning of each kind (:mod:`sb3_r2.common.ranked_reward_checks`): no ``Monitor`` inside, most
    of the buffer tied with the threshold (a coin-flip ranked reward), every episode truncated with
    ``rank_truncated=False``.

    :param env: the env to wrap.
    :param percentile: alpha of :class:`RankedRewardBuffer`, ``None`` for Rank-Free.
    :param buffer_size: capacity of the buffer.
    :param max_reward: returns ``>=`` this always rank ``+1`` (``1.0`` for bin packing).
    :param seed: seed of the tie-breaking coin; ``None``: taken from the first ``reset(seed=...)``.
    :param rank_truncated: also rank episodes that end by truncation (e.g. a ``TimeLimit``). With
        ``False`` such an episode is not stored and its last reward is ``0.0``; ``info`` then has
        ``raw_return`` only.
    """

    def __init__(
        self,
        env: gym.Env,
        percentile: float | None = 75.0,
        buffer_size: int = 250,
        max_reward: float | None = None,
        seed: int | None = None,
        rank_truncated: bool = True,
    ) -> None:
        # recorded so that env.spec (and gymnasium's env checker) can re-create the wrapped env
        gym.utils.RecordConstructorArgs.__init__(
            self,
            percentile=percentile,
            buffer_size=buffer_size,
            max_reward=max_reward,
            seed=seed,
            rank_truncated=rank_truncated,
        )
        gym.Wrapper.__init__(self, env)
        self.buffer = RankedRewardBuffer(buffer_size=buffer_size, percentile=percentile, max_reward=max_reward, seed=seed)
        self.rank_truncated = bool(rank_truncated)
        self._coin_seeded = seed is not None
        self._episode_return = 0.0
        self._watch = RankedRewardWatch(type(self).__name__, "Monitor")
        # SB3 adds its own Monitor outside unless one is in the chain (is_wrapped(env, Monitor)); nothing else counts
        self._sb3_monitor = bool(env_monitors(env))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None and not self._coin_seeded:
            self.buffer.reseed([int(seed), _COIN_SALT])
            self._coin_seeded = True
        self._episode_return = 0.0
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        raw = float(reward)
        self._episode_return += raw
        info["raw_reward"] = raw
        out = 0.0
        if terminated or truncated:
            info["raw_return"] = self._episode_return
            if terminated or self.rank_truncated:
                z, thr = self.buffer.add_and_rank(self._episode_return)
                info["rank_threshold"] = thr
                info["ranked_reward"] = z
                out = z
            self._episode_return = 0.0
            self._watch.episode_end(
                info,
                truncated=not terminated,
                rank_truncated=self.rank_truncated,
                buffer=self.buffer,
                sb3_monitor=self._sb3_monitor,
            )
        return obs, out, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Legal actions of the wrapped env (sb3-contrib's MaskablePPO calls this)."""
        return self.env.get_wrapper_attr("action_masks")()


class VecRankedReward(VecEnvWrapper):
    """:class:`RankedRewardWrapper` for an SB3 ``VecEnv``, with one buffer shared by all sub-envs.

    One agent, one buffer, as in the paper: the episodes of all sub-envs go into the same ``B`` in the
    order they end (sub-envs that end on the same step in index order). SB3 auto-resets finished
    sub-envs, so an episode ends where ``dones[i]`` is true; it ended by truncation only when
    ``infos[i]["TimeLimit.truncated"]`` is true. The rewards of the inner ``VecEnv`` are usually float32,
    so returns are summed from float32 rewards. Use ``VecMonitor`` inside this wrapper to log raw returns.

    :param venv: the vectorized env to wrap.
    :param percentile: alpha of :class:`RankedRewardBuffer`, ``None`` for Rank-Free.
    :param buffer_size: capacity of the shared buffer.
    :param max_reward: returns ``>=`` this always rank ``+1``.
    :param seed: seed of the tie-breaking coin; ``None``: taken from the first :meth:`seed` call.
    :param rank_truncated: also rank episodes that end by truncation.
    """

    def __init__(
        self,
        venv: VecEnv,
        percentile: float | None = 75.0,
        buffer_size: int = 250,
        max_reward: float | None = None,
        seed: int | None = None,
        rank_truncated: bool = True,
    ) -> None:
        super().__init__(venv)
        self.buffer = RankedRewardBuffer(buffer_size=buffer_size, percentile=percentile, max_reward=max_reward, seed=seed)
        self.rank_truncated = bool(rank_truncated)
        self._coin_seeded = seed is not None
        self._returns = np.zeros(self.num_envs, dtype=np.float64)
        self._watch = RankedRewardWatch(type(self).__name__, "VecMonitor")

    def seed(self, seed: int | None = None) -> list[int | None]:
        if seed is not None and not self._coin_seeded:
            self.buffer.reseed([int(seed), _COIN_SALT])
            self._coin_seeded = True
        return self.venv.seed(seed)

    def reset(self) -> VecEnvObs:
        self._returns[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        out = np.zeros(self.num_envs, dtype=np.float32)
        for i in range(self.num_envs):
            raw = float(rewards[i])
            self._returns[i] += raw
            infos[i]["raw_reward"] = raw
            if not dones[i]:
                continue
            ret = float(self._returns[i])
            self._returns[i] = 0.0
            infos[i]["raw_return"] = ret
            truncated = bool(infos[i].get("TimeLimit.truncated", False))
            if self.rank_truncated or not truncated:
                z, thr = self.buffer.add_and_rank(ret)
                infos[i]["rank_threshold"] = thr
                infos[i]["ranked_reward"] = z
                out[i] = z
            self._watch.episode_end(infos[i], truncated=truncated, rank_truncated=self.rank_truncated, buffer=self.buffer)
        return obs, out, dones, infos

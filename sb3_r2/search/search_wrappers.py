"""What the tree search does with the gymnasium wrappers around a searchable env.

The search steps the *unwrapped* env (:func:`~sb3_r2.search.simulators.as_simulator`): it stores states and
restores them, which a wrapper's own counters and buffers cannot follow. So:

* ``TimeLimit`` is honoured: its step limit becomes part of the search state (:class:`TimeLimitSimulator`); a state
  at the limit is terminal and its last step is truncated, as the wrapped env would give.
* SB3's ``Monitor`` and gymnasium's ``OrderEnforcing``, ``PassiveEnvChecker`` and ``RecordEpisodeStatistics``
  change nothing that the search sees (``gym.make`` and SB3 add the first three themselves), nor does a
  ``FilterObservation`` that keeps ``"actions"`` and ``"action_mask"`` (all the set network and the search read):
  they are skipped silently.
* Every other wrapper (``TransformReward``, ``RankedRewardWrapper``, an observation wrapper ...) is bypassed, with
  one :class:`BypassedWrapperWarning` per env naming them.
"""

from __future__ import annotations

import warnings
import weakref
from typing import Any, NamedTuple

import gymnasium as gym
from gymnasium import spaces
from gymnasium.wrappers import FilterObservation, OrderEnforcing, PassiveEnvChecker, RecordEpisodeStatistics, TimeLimit

__all__ = ["BypassedWrapperWarning", "TimeLimitSimulator", "TimedState", "search_wrappers", "warn_bypassed"]

#: wrappers that change neither the dynamics, the rewards nor the observations
_TRANSPARENT: tuple[type, ...] = (OrderEnforcing, PassiveEnvChecker, RecordEpisodeStatistics)


class BypassedWrapperWarning(UserWarning):
    """The search steps the unwrapped env, so these wrappers do not act in self-play or in the search."""


def _is_transparent(wrapper: Any) -> bool:
    from stable_baselines3.common.monitor import Monitor  # local: SB3 is heavy, this module is imported by the search

    if isinstance(wrapper, FilterObservation):  # harmless while it keeps the keys the search and the set network read
        space = wrapper.observation_space
        return isinstance(space, spaces.Dict) and {"actions", "action_mask"} <= set(space.spaces)
    return isinstance(wrapper, (Monitor, *_TRANSPARENT))


def search_wrappers(env: Any) -> tuple[int | None, int, list[str]]:
    """The wrappers around ``env.unwrapped`` as the search sees them.

    :param env: a gymnasium env, wrapped or not.
    :return: ``(step limit or None, steps already taken toward it, names of the bypassed wrappers, outermost
        first)``; with nested ``TimeLimit`` wrappers the one that ends the episode first counts.
    """
    limit: int | None = None
    elapsed = 0
    bypassed: list[str] = []
    while isinstance(env, gym.Wrapper):
        if isinstance(env, TimeLimit):
            steps = int(getattr(env, "_elapsed_steps", None) or 0)
            if limit is None or env._max_episode_steps - steps < limit - elapsed:
                limit, elapsed = int(env._max_episode_steps), steps
        elif not _is_transparent(env):
            bypassed.append(type(env).__name__)
        env = env.env
    return limit, elapsed, bypassed


# envs already warned about: one warning per env, however often R2Zero or solve look at it
_warned: weakref.WeakSet = weakref.WeakSet()


def warn_bypassed(env: Any, bypassed: list[str], *, stacklevel: int = 3) -> None:
    """One :class:`BypassedWrapperWarning` per ``env`` naming the wrappers the search does not step through."""
    if not bypassed:
        return
    try:
        if env in _warned:
            return
        _warned.add(env)
    except TypeError:  # not weak-referenceable: warn every time rather than never
        pass
    hint = (
        " (R2Zero ranks the returns itself: RankedRewardWrapper is for other algorithms)"
        if "RankedRewardWrapper" in bypassed
        else ""
    )
    warnings.warn(
        f"the tree search steps env.unwrapped and bypasses the wrapper(s) {', '.join(bypassed)}: they change "
        f"nothing in self-play or in solve (only TimeLimit is honoured); move their effect into the env itself{hint}",
        BypassedWrapperWarning,
        stacklevel=stacklevel,
    )


class TimedState(NamedTuple):
    """A state of :class:`TimeLimitSimulator`: the inner env's state and the steps taken since the reset."""

    inner: Any
    elapsed: int


class TimeLimitSimulator:
    """A searchable env under gymnasium's ``TimeLimit``: the step count is part of the state.

    One simulator serves every game of the search, so the count cannot live in the simulator: each
    :class:`TimedState` carries it, and a state with ``elapsed == max_episode_steps`` is the end of its episode (its
    last step returned ``truncated=True`` and ``info["TimeLimit.truncated"]``, as SB3's VecEnvs report it).

    :param env: the searchable (unwrapped) env.
    :param max_episode_steps: the ``TimeLimit``'s limit.
    :param elapsed: steps already taken in the env's current episode (a wrapped env handed over mid-episode).
    """

    def __init__(self, env: Any, max_episode_steps: int, elapsed: int = 0) -> None:
        self.env = env
        self.max_episode_steps = int(max_episode_steps)
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self._elapsed = int(elapsed)

    @property
    def unwrapped(self) -> Any:
        return self.env

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._elapsed = 0
        return self.env.reset(**kwargs)

    def get_state(self) -> TimedState:
        return TimedState(self.env.get_state(), self._elapsed)

    def set_state(self, state: TimedState) -> None:
        if not isinstance(state, TimedState):
            raise TypeError(f"a TimeLimit search state is a TimedState, got {type(state).__name__}")
        self.env.set_state(state.inner)
        self._elapsed = int(state.elapsed)

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._elapsed += 1
        if self._elapsed >= self.max_episode_steps:  # gymnasium's rule: truncated at the limit, even if terminated
            truncated = True
            if not terminated:
                info = {**info, "TimeLimit.truncated": True}
        return obs, reward, terminated, truncated, info

    def observe(self) -> Any:
        return self.env.observe()

    def action_masks(self) -> Any:
        return self.env.action_masks()

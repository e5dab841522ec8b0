"""Periodic evaluation on a fixed test set during training: ``eval/mean_reward``, ``eval/success_rate`` and pictures."""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from sb3_r2.common.files import atomic_path

__all__ = ["PackingEvalCallback", "play_test_set"]

#: ``on_pictures(frames, captions, num_timesteps)``: the final frames (``(H, W, 3)`` uint8) of the first episodes
PictureHook = Callable[[list[np.ndarray], list[str], int], None]


def play_test_set(
    model: Any, env: gym.Env, instances: Sequence[np.ndarray], *, deterministic: bool = True, n_pictures: int = 0
) -> dict[str, Any]:
    """Play one episode of ``env`` per instance with ``model.predict``, from ``reset(options={"items": instance})``.

    The legal actions go to ``predict(action_masks=...)`` when the model takes them (sb3-contrib's MaskablePPO);
    models that read the mask from the observation (R2Zero) get the observation alone.

    :param env: a bin-packing env holding at least as many items as the largest instance (the training env's
        settings, so that its observations fit the model).
    :param instances: the test set: ``(N_k, dim)`` item arrays, or an :class:`~sb3_r2.envs.InstanceSet`.
    :param n_pictures: render the final state of this many first episodes (``env`` in ``render_mode="rgb_array"``).
    :return: ``{"rewards": (n,), "lengths": (n,), "successes": (n,) bool, "pictures": [(H, W, 3)], "captions": [str]}``.
    """
    takes_masks = "action_masks" in inspect.signature(model.predict).parameters
    ids = list(getattr(instances, "ids", range(len(instances))))
    items = list(getattr(instances, "items", instances))
    rewards, lengths, successes, pictures, captions = [], [], [], [], []
    for k, its in enumerate(items):
        obs, _ = env.reset(options={"items": its})
        done, total, info, length = False, 0.0, {}, 0
        while not done:
            length += 1
            kwargs = {"action_masks": env.unwrapped.action_masks()} if takes_masks else {}
            action, _ = model.predict(obs, deterministic=deterministic, **kwargs)
            obs, reward, terminated, truncated, info = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
        rewards.append(total)
        lengths.append(length)
        successes.append(bool(info.get("is_success", False)))
        if k < n_pictures:
            pictures.append(env.render())
            captions.append(f"instance {ids[k]}: reward {total:.3f}")
    return {
        "rewards": np.array(rewards),
        "lengths": np.array(lengths),
        "successes": np.array(successes, dtype=bool),
        "pictures": pictures,
        "captions": captions,
    }


class PackingEvalCallback(EvalCallback):
    """Evaluate the model on a fixed test set every ``every`` iterations (rollouts) and at the end of training.

    SB3's :class:`~stable_baselines3.common.callbacks.EvalCallback`, except when and on what it evaluates: it plays
    the same instances every time (:func:`play_test_set`), so the curve compares one network with the next, and it
    runs at iteration boundaries: at the next ``on_rollout_start``, after the update (for
    :class:`~sb3_r2.r2zero.R2Zero`: after ``train``), as :class:`~sb3_r2.common.checkpoint.IterationCheckpoint`
    does. The rest is EvalCallback's: it logs ``eval/mean_reward`` (mean return) and ``eval/success_rate`` (share of
    ``info["is_success"]``) and dumps them at the current number of moves; ``log_path`` gets ``evaluations.npz``
    (``timesteps``, ``results``, ``ep_lengths``, ``successes``), ``best_model_save_path`` gets ``best_model.zip``
    (both written atomically); ``last_mean_reward`` and ``best_mean_reward`` are kept, ``callback_on_new_best``
    runs on a new best (e.g. ``StopTrainingOnRewardThreshold``) and ``callback_after_eval`` after each evaluation
    (e.g. ``StopTrainingOnNoModelImprovement``): when one returns ``False``, training stops at the next move.

    :param eval_env: an env of the training env's settings (and, for ``n_pictures``, ``render_mode="rgb_array"``).
    :param instances: the fixed test set, ``(N_k, dim)`` item arrays or an :class:`~sb3_r2.envs.InstanceSet`, each
        of at most ``eval_env``'s ``n_items`` items.
    :param every: iterations between evaluations, ``>= 1``.
    :param n_pictures: final packings rendered per evaluation and passed to ``on_pictures``.
    :param on_pictures: ``on_pictures(frames, captions, num_timesteps)``, e.g. to log ``wandb.Image`` s; no
        pictures are drawn without it.
    :param deterministic: greedy actions (default).
    :param log_path: folder for ``evaluations.npz`` (default: none written).
    :param best_model_save_path: folder for ``best_model.zip`` (default: none written).
    :param callback_on_new_best: run when the mean reward beats the best so far.
    :param callback_after_eval: run after every evaluation.
    :param verbose: 1 prints one line per evaluation.
    """

    def __init__(
        self,
        eval_env: gym.Env,
        instances: Sequence[np.ndarray],
        *,
        every: int = 1,
        n_pictures: int = 0,
        on_pictures: PictureHook | None = None,
        deterministic: bool = True,
        log_path: str | None = None,
        best_model_save_path: str | None = None,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        verbose: int = 0,
    ) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        if len(instances) == 0:
            raise ValueError("instances is empty: the test set needs at least one instance")
        limit = getattr(eval_env.unwrapped, "n_items", None)
        largest = max(len(x) for x in getattr(instances, "items", instances))
        if limit is not None and largest > limit:
            raise ValueError(f"the test set has an instance of {largest} items, the evaluation env holds at most {limit}")
        # eval_freq=0: EvalCallback's step-count schedule is off, evaluations come at iteration boundaries
        super().__init__(
            eval_env,
            callback_on_new_best=callback_on_new_best,
            callback_after_eval=callback_after_eval,
            n_eval_episodes=len(instances),
            eval_freq=0,
            log_path=log_path,
            best_model_save_path=best_model_save_path,
            deterministic=deterministic,
            verbose=verbose,
            warn=False,
        )
        # EvalCallback keeps a VecEnv of it in self.eval_env; the test set is played on the env itself (reset options)
        self.test_env, self.instances, self.every = eval_env, instances, every
        self.n_pictures = n_pictures if on_pictures is not None else 0
        self.on_pictures = on_pictures
        self._rollouts = 0
        self._last_eval_at: int | None = None
        self._continue_training = True
        self.evaluations_successes: list[list[bool]] = []
        #: ``(num_timesteps, mean_reward, success_rate)`` of every evaluation
        self.evaluations: list[tuple[int, float, float]] = []

    def evaluate(self) -> tuple[float, float]:
        """Play the test set now, log and dump ``eval/*``, write and call what EvalCallback does; returns
        ``(mean_reward, success_rate)``."""
        out = play_test_set(
            self.model, self.test_env, self.instances, deterministic=self.deterministic, n_pictures=self.n_pictures
        )
        mean_reward, success_rate = float(out["rewards"].mean()), float(out["successes"].mean())
        self.logger.record("eval/mean_reward", mean_reward)
        self.logger.record("eval/success_rate", success_rate)
        self.logger.dump(self.num_timesteps)
        if self.on_pictures is not None and out["pictures"]:
            self.on_pictures(out["pictures"], out["captions"], self.num_timesteps)
        self.evaluations.append((self.num_timesteps, mean_reward, success_rate))
        self._last_eval_at = self.num_timesteps
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(out["rewards"].tolist())
        self.evaluations_length.append(out["lengths"].tolist())
        self.evaluations_successes.append(out["successes"].tolist())
        if self.log_path is not None:
            with atomic_path(self.log_path + ".npz") as tmp, open(tmp, "wb") as f:
                np.savez(
                    f,
                    timesteps=self.evaluations_timesteps,
                    results=self.evaluations_results,
                    ep_lengths=self.evaluations_length,
                    successes=self.evaluations_successes,
                )
        if self.verbose:
            print(f"eval at {self.num_timesteps} moves: mean reward {mean_reward:.4f}, success rate {success_rate:.2%}")
        self.last_mean_reward = mean_reward
        if mean_reward > self.best_mean_reward:
            self.best_mean_reward = mean_reward
            if self.best_model_save_path is not None:
                with atomic_path(os.path.join(self.best_model_save_path, "best_model.zip")) as tmp:
                    self.model.save(tmp)
            if self.callback_on_new_best is not None:
                self._continue_training = self.callback_on_new_best.on_step() and self._continue_training
        if self.callback is not None:
            self._continue_training = self._on_event() and self._continue_training
        return mean_reward, success_rate

    def _on_rollout_start(self) -> None:
        self._rollouts += 1
        # the first rollout of a learn call follows no update
        if self._rollouts > 1 and (self._rollouts - 1) % self.every == 0:
            self.evaluate()

    def _on_training_end(self) -> None:
        # after a stop asked for by an evaluation's callback, the network is the one just evaluated
        if self._last_eval_at != self.num_timesteps and self._continue_training:
            self.evaluate()

    def _on_step(self) -> bool:
        return self._continue_training

"""Optuna samplers for ``python -m sb3_r2.zoo train -optimize`` with ``r2zero`` and ``ppo_mask``.

rl-baselines3-zoo looks a sampler up by algorithm name in ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` (and
turns a stored trial back into hyperparameters with ``HYPERPARAMS_CONVERTER``); :func:`register_samplers` adds
these two. Imports ``optuna`` and ``rl_zoo3`` (``pip install "sb3-r2[zoo]"``).

Both samplers leave the compute budget to the hyperparameter file and ``-params``: for ``r2zero`` the search and
self-play sizes (``n_simulations``, ``n_parallel_games``, ``episodes_per_iteration``: more is better and slower,
so a tuner would only pick the largest), for ``ppo_mask`` ``n_envs``; and neither samples ``gamma``: the only
reward is ``C*/C`` at the end of a game of fixed length ``n_items``, so a discount only rescales it.
"""

from __future__ import annotations

from typing import Any

import optuna
from rl_zoo3.hyperparams_opt import convert_onpolicy_params

__all__ = ["convert_ppo_mask_params", "register_samplers", "sample_ppo_mask_params", "sample_r2zero_params"]


def sample_r2zero_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """R2Zero's learning settings: the ranked-reward ``percentile`` (the paper's alpha, sec. 3.3: 50-90 %), the
    network's ``learning_rate``, ``batch_size``, ``gradient_steps`` per iteration and ``value_loss_coef``, and the
    search's ``c_puct`` and root noise ``dirichlet_fraction``. The zoo's sampler signature; the arguments after
    ``trial`` are unused."""
    return {
        "percentile": trial.suggest_categorical("percentile", [50, 65, 75, 85, 90]),
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "batch_size": trial.suggest_categorical("batch_size", [16, 32, 64, 128]),
        "gradient_steps": trial.suggest_categorical("gradient_steps", [10, 25, 50, 100]),
        "value_loss_coef": trial.suggest_float("value_loss_coef", 0.25, 4.0, log=True),
        "c_puct": trial.suggest_float("c_puct", 0.5, 4.0, log=True),
        "dirichlet_fraction": trial.suggest_categorical("dirichlet_fraction", [0.0, 0.1, 0.25, 0.5]),
    }


def sample_ppo_mask_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """MaskablePPO's settings, as the zoo's ``sample_ppo_params`` samples PPO's, with ``gamma`` left at the file's
    value and rollouts of 32-512 steps per env (games are ``n_items`` moves long, not the thousands of a control
    task). Returns the hyperparameters (:func:`convert_ppo_mask_params`)."""
    sampled = {
        "n_steps_pow": trial.suggest_int("n_steps_pow", 5, 9),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 5, 9),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 0.0001, 0.1, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 0.1, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3, 0.4]),
        "n_epochs": trial.suggest_categorical("n_epochs", [1, 4, 10]),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 0.3, 2),
        "net_arch": trial.suggest_categorical("net_arch", ["tiny", "small", "medium"]),
        "activation_fn": trial.suggest_categorical("activation_fn", ["tanh", "relu"]),
    }
    trial.set_user_attr("n_steps", 2 ** sampled["n_steps_pow"])
    trial.set_user_attr("batch_size", 2 ** sampled["batch_size_pow"])
    return convert_ppo_mask_params(sampled)


def convert_ppo_mask_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """:func:`sample_ppo_mask_params`'s trial parameters as hyperparameters: the zoo's on-policy conversion, without
    the ``gamma`` it adds (left to the hyperparameter file)."""
    out = convert_onpolicy_params({**sampled_params, "one_minus_gamma": 0.0})
    del out["gamma"]
    return out


def register_samplers() -> None:
    """Add the two samplers (and their converters) to rl_zoo3's tables, which its experiment manager reads."""
    from rl_zoo3 import hyperparams_opt

    hyperparams_opt.HYPERPARAMS_SAMPLER.update(r2zero=sample_r2zero_params, ppo_mask=sample_ppo_mask_params)
    # r2zero's trial parameters are its hyperparameters already
    hyperparams_opt.HYPERPARAMS_CONVERTER.update(r2zero=dict, ppo_mask=convert_ppo_mask_params)

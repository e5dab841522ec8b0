"""Train an R2Zero model (Algorithm 1 of the R2 paper) on a bin-packing env and save it.

Example: ``sb3-r2 train --env BinPack2D-v0 --n-items 10 --percentile 75 --simulations 300 --total-timesteps 100000
--save model.zip``. ``--percentile none`` trains Rank-Free; ``--wandb`` logs to Weights & Biases (tensorboard
sync). Ctrl-C stops training and still saves the model.
"""

from __future__ import annotations

import argparse
import functools
import os
import time

from sb3_r2.common.argtypes import non_negative_float, non_negative_int, optional_float, percentile_or_none, positive_int

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``sb3-r2 train``: the env, every :class:`~sb3_r2.r2zero.R2Zero` parameter, and I/O."""
    e = p.add_argument_group("environment")
    e.add_argument("--env", default="BinPack2D-v0", help="environment id (default: BinPack2D-v0)")
    e.add_argument("--n-items", type=positive_int, default=10, help="items per instance (default: 10)")
    e.add_argument("--side", type=positive_int, default=10, help="side of the square/cube cut into items (default: 10)")
    a = p.add_argument_group("R2Zero (paper defaults, sec. 5)")
    a.add_argument("--total-timesteps", type=positive_int, required=True, help="moves to play in total")
    a.add_argument(
        "--percentile", type=percentile_or_none, default=75.0, help="ranking percentile alpha, or 'none' (default: 75)"
    )
    a.add_argument("--max-reward", type=optional_float, default=1.0, help="return that always ranks +1, or 'none' (1)")
    a.add_argument("--simulations", type=positive_int, default=300, help="MCTS simulations per move (default: 300)")
    a.add_argument("--episodes-per-iteration", type=positive_int, default=50, help="games per iteration (default: 50)")
    a.add_argument("--reward-buffer-size", type=positive_int, default=250, help="ranked-reward buffer size (default: 250)")
    a.add_argument("--replay-games", type=positive_int, default=500, help="games kept in the replay D (default: 500)")
    a.add_argument("--batch-size", type=positive_int, default=32, help="mini-batch size (default: 32)")
    a.add_argument("--gradient-steps", type=non_negative_int, default=50, help="Adam steps per iteration (default: 50)")
    a.add_argument("--learning-rate", type=float, default=1e-3, help="Adam learning rate (default: 1e-3)")
    a.add_argument("--c-puct", type=float, default=1.25, help="PUCT exploration constant (default: 1.25)")
    a.add_argument("--dirichlet-alpha", type=float, default=0.3, help="root Dirichlet noise concentration (default: 0.3)")
    a.add_argument("--dirichlet-fraction", type=float, default=0.25, help="root noise weight, 0 = off (default: 0.25)")
    a.add_argument("--temperature", type=float, default=1.0, help="move sampling temperature, 0 = greedy (default: 1)")
    a.add_argument("--n-parallel-games", type=positive_int, default=50, help="games searched in lockstep (default: 50)")
    a.add_argument("--value-loss-coef", type=float, default=1.0, help="weight of the value loss (default: 1)")
    a.add_argument("--embed-dim", type=positive_int, default=128, help="candidate embedding width (default: 128)")
    a.add_argument("--n-layers", type=positive_int, default=2, help="layers of the candidate MLP (default: 2)")
    a.add_argument("--head-dim", type=positive_int, default=128, help="hidden width of the heads (default: 128)")
    a.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    a.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda (default: auto)")
    a.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads (default: 1; small batches)")
    o = p.add_argument_group("output")
    o.add_argument("--save", required=True, help="model file to write (.zip)")
    o.add_argument("--resume", default=None, help="continue training this saved model (its settings win)")
    o.add_argument(
        "--init-model",
        default=None,
        help="start from the network of this model, e.g. one trained on another number of items (flags set the rest)",
    )
    o.add_argument(
        "--time-budget", type=non_negative_float, default=0, help="also stop after this many seconds of training (0: none)"
    )
    o.add_argument("--budget-clock", choices=("cpu", "wall"), default="cpu", help="what --time-budget counts (default: cpu)")
    o.add_argument("--save-replay", default=None, help="also pickle the replay D here")
    o.add_argument("--checkpoint-freq", type=non_negative_int, default=0, help="checkpoint every N moves (0: never)")
    o.add_argument("--tensorboard-log", default=None, help="tensorboard folder (default: runs/ with --wandb, else none)")
    o.add_argument("--log-interval", type=positive_int, default=1, help="dump logs every N iterations (default: 1)")
    o.add_argument("--wandb", action="store_true", help="log to Weights & Biases (wandb.init(sync_tensorboard=True))")
    o.add_argument("--wandb-project", default="sb3-r2", help="wandb project (default: sb3-r2)")
    o.add_argument("--progress-bar", action="store_true", help="show a progress bar")
    o.add_argument("--verbose", type=int, default=1, help="0 quiet, 1 logs (default: 1)")


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import torch as th
    from stable_baselines3.common.callbacks import CheckpointCallback

    import sb3_r2  # noqa: F401
    from sb3_r2.r2zero import R2Zero

    if args.resume and args.init_model:
        raise ValueError("--resume and --init-model exclude each other: --resume continues a run, --init-model starts one")
    th.set_num_threads(args.threads)
    env_id = args.env if ":" in args.env else f"sb3_r2:{args.env}"
    env = gym.make(env_id, n_items=args.n_items, side=args.side)
    tb = args.tensorboard_log or ("runs" if args.wandb else None)
    callbacks = []
    run_ = None
    if args.wandb:
        import wandb
        from wandb.integration.sb3 import WandbCallback

        run_ = wandb.init(project=args.wandb_project, config=vars(args), sync_tensorboard=True)
        callbacks.append(WandbCallback(verbose=0))
    if args.checkpoint_freq:
        folder = os.path.splitext(args.save)[0] + "_checkpoints"
        callbacks.append(CheckpointCallback(args.checkpoint_freq, folder, name_prefix="r2zero"))
    if args.time_budget:
        from sb3_r2.common.callbacks import StopTrainingOnTimeBudget

        callbacks.append(StopTrainingOnTimeBudget(args.time_budget, clock=args.budget_clock, verbose=args.verbose))
    if args.resume:
        model = R2Zero.load(args.resume, env=env, device=args.device, tensorboard_log=tb, verbose=args.verbose)
    else:
        warm = args.init_model is not None
        build = functools.partial(R2Zero.warm_start, args.init_model) if warm else functools.partial(R2Zero, "SetPolicy")
        model = build(
            env,
            learning_rate=args.learning_rate,
            episodes_per_iteration=args.episodes_per_iteration,
            reward_buffer_size=args.reward_buffer_size,
            percentile=args.percentile,
            max_reward=args.max_reward,
            n_simulations=args.simulations,
            replay_games=args.replay_games,
            batch_size=args.batch_size,
            gradient_steps=args.gradient_steps,
            c_puct=args.c_puct,
            dirichlet_alpha=args.dirichlet_alpha,
            dirichlet_fraction=args.dirichlet_fraction,
            temperature=args.temperature,
            n_parallel_games=args.n_parallel_games,
            value_loss_coef=args.value_loss_coef,
            policy_kwargs={"embed_dim": args.embed_dim, "n_layers": args.n_layers, "head_dim": args.head_dim},
            tensorboard_log=tb,
            verbose=args.verbose,
            seed=args.seed,
            device=args.device,
        )
    t0 = time.time()
    status = 0
    try:
        model.learn(
            args.total_timesteps,
            callback=callbacks or None,
            log_interval=args.log_interval,
            reset_num_timesteps=not args.resume,
            progress_bar=args.progress_bar,
        )
    except KeyboardInterrupt:
        print("sb3-r2 train: interrupted, saving the model as it is")
        status = 130
    model.save(args.save)
    if args.save_replay:
        model.save_replay_buffer(args.save_replay)
    print(f"trained {model.num_timesteps} moves in {time.time() - t0:.0f} s; wrote {args.save}")
    if run_ is not None:
        run_.finish()
    return status

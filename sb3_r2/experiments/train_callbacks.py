"""The callbacks ``sb3-r2 train`` adds to SB3's: the periodic evaluation on a fixed test set (``--eval-every``) and the
wandb output of the SB3 logger (``--wandb``)."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["eval_callback", "wandb_logging"]


def eval_callback(args: argparse.Namespace, env: Any, every: int, *, wandb_run: Any = None) -> Any:
    """The periodic evaluation on the fixed test set; with wandb, its packings are logged as ``wandb.Image`` s."""
    import gymnasium as gym
    import numpy as np

    from sb3_r2.common.evaluation import PackingEvalCallback
    from sb3_r2.envs import load_instances
    from sb3_r2.envs.generator import generate_set, generator_header

    base = env.unwrapped
    if args.eval_instances is not None:
        instances: Any = load_instances(args.eval_instances)
        if instances.dim != base.dim:
            raise ValueError(f"--eval-instances {args.eval_instances}: {instances.dim}D instances, the env is {base.dim}D")
    else:  # of the env's family (cut: the same sets as before the family existed)
        rng = np.random.default_rng(args.eval_seed)
        family = [getattr(base, k, None) for k in ("generator", "edge_min", "edge_max")]
        header = generator_header(family[0] or "cut", base.side, family[1], family[2])
        instances = generate_set(header, base.dim, base.n_items, args.eval_episodes, rng)
    eval_env = gym.make(
        env.spec, n_items=base.n_items, side=base.side, max_candidates=base.max_candidates, render_mode="rgb_array"
    )
    on_pictures = None
    if wandb_run is not None and args.eval_pictures:
        import wandb

        def on_pictures(frames: list, captions: list, step: int) -> None:
            images = [wandb.Image(f, caption=c) for f, c in zip(frames, captions)]
            wandb_run.log({"eval/packings": images, "global_step": step})

    return PackingEvalCallback(
        eval_env, instances, every=every, n_pictures=args.eval_pictures, on_pictures=on_pictures, verbose=args.verbose
    )


def wandb_logging(run: Any) -> Any:
    """A callback that adds wandb to the SB3 logger's outputs: every dumped scalar goes to the run's history at once.

    Not ``sync_tensorboard``: wandb reads the tensorboard files on its own schedule, and at the end of short runs it sometimes
    missed every dump (tests/test_wandb_train.py). Tensorboard is still written, under ``runs/{run.id}``.
    """
    from numbers import Real

    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import KVWriter

    class WandbOutput(KVWriter):
        def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
            scalars = {
                k: v for k, v in key_values.items() if isinstance(v, Real) and "wandb" not in (key_excluded.get(k) or ())
            }
            if scalars:
                run.log({**scalars, "global_step": step})

        def close(self) -> None:
            pass

    class WandbLogging(BaseCallback):
        def _on_training_start(self) -> None:
            self.logger.output_formats.append(WandbOutput())

        def _on_step(self) -> bool:
            return True

    return WandbLogging()

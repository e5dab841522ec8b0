"""Train an R2Zero model (Algorithm 1 of the R2 paper) on a bin-packing env or ``TSP-v0`` and save it.

Example: ``sb3-r2 train --env BinPack2D-v0 --n-items 10 --percentile 75 --simulations 300 --total-timesteps 100000
--save model.zip``. ``--generator uniform --edge-min 2 --edge-max 15`` trains on instances without a perfect
packing (:mod:`.family_flags`; the model's ``trained_on`` records the family). ``--percentile none`` trains
Rank-Free; ``--wandb`` logs to Weights & Biases (every logged scalar, tensorboard under ``runs/{run.id}``, the model
uploaded from ``models/{run.id}``, and the periodic evaluation on a fixed test set, ``--eval-every``, with its
packings as ``wandb.Image`` s; docs/ecosystem.md).

Nothing of an interrupted run is lost. After every iteration (``--checkpoint-every``) the model, the replay
``D`` and a progress record go to ``NAME.ckpt/`` next to ``--save NAME.zip``, each file written whole
(temporary file, then rename); ``--resume NAME.ckpt`` continues from there exactly as the uninterrupted run
would (same network after the same iterations), even after ``kill -9``. Ctrl-C (SIGINT) and SIGTERM stop at
the next move and save the model as it is (exit 130 and 143); the checkpoint stays for ``--resume``. A second
signal stops training at once, but waits for the model while it is being saved. One after training (in the final
save, a line says so, or the exit) stops nothing: exit 0, the files whole. A run that ends normally writes ``--save``
and removes its checkpoint (only the files it wrote there). Every output path is checked first (:mod:`.train_outputs`).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_r2.common.checkpoint import IterationCheckpoint, TrainingCheckpoint
from sb3_r2.common.files import check_writable, check_writable_folder
from sb3_r2.common.interrupts import STOP_SIGNALS, late_signal_line, restore_handlers
from sb3_r2.experiments.argtypes import ARG_TYPES, non_negative_float, non_negative_int, positive_int
from sb3_r2.experiments.family_flags import add_family_arguments, family_from_args, family_from_record, family_record
from sb3_r2.experiments.train_callbacks import eval_callback, wandb_logging
from sb3_r2.experiments.train_env import (
    DEFAULT_ENV,
    add_tsp_arguments,
    calibrate_tsp_threshold,
    make_train_env,
    selfplay_rollout_for,
    settings_from_record,
    spent_from_record,
)
from sb3_r2.experiments.train_outputs import check_apart, check_space, learn_or_disk_full, save_final
from sb3_r2.r2zero.config import config_fields

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``sb3-r2 train``: the env, every :class:`~sb3_r2.r2zero.R2Zero` parameter, and I/O."""
    e = p.add_argument_group("environment")
    # None: not given (a checkpoint's env is then taken only if registered, sb3_r2.experiments.train_env)
    e.add_argument("--env", default=None, help=f"environment id (default: {DEFAULT_ENV})")
    e.add_argument("--n-items", type=positive_int, default=10, help="items per instance (default: 10)")
    e.add_argument("--side", type=positive_int, default=10, help="side of the square/cube cut into items (default: 10)")
    add_family_arguments(e)
    add_tsp_arguments(e)
    a = p.add_argument_group("R2Zero (paper defaults, sec. 5)")
    a.add_argument("--total-timesteps", type=positive_int, required=True, help="moves to play in total")
    add_config_arguments(a, exclude=("n_threads",))
    a.add_argument(
        "--policy",
        choices=("SetPolicy", "AttentionSetPolicy", "TSPAttentionPolicy"),
        default="SetPolicy",
        help="the network: the paper's set network, candidates attending to the unplaced items, or (TSP-v0) an "
        "attention encoder over all cities (default: SetPolicy)",
    )
    a.add_argument("--embed-dim", type=positive_int, default=128, help="candidate embedding width (default: 128)")
    a.add_argument("--n-layers", type=positive_int, default=2, help="layers of the candidate MLP (default: 2)")
    a.add_argument("--head-dim", type=positive_int, default=128, help="hidden width of the heads (default: 128)")
    a.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    a.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda (default: auto)")
    add_config_arguments(a, include=("n_threads",))
    o = p.add_argument_group("output and resuming")
    o.add_argument("--save", required=True, help="model file to write (.zip; written when training ends or is stopped)")
    o.add_argument(
        "--checkpoint-every",
        type=non_negative_int,
        default=1,
        metavar="N",
        help="checkpoint model, replay D and progress after every N iterations (default: 1; 0: never)",
    )
    o.add_argument("--checkpoint-dir", default=None, help="checkpoint folder (default: the --save name with .ckpt)")
    o.add_argument(
        "--resume",
        default=None,
        help="continue a run: a checkpoint folder (exactly where it stopped) or a saved model; "
        "the saved settings win, --total-timesteps counts the moves already played",
    )
    o.add_argument("--load-replay", default=None, help="with --resume MODEL.zip: the replay D to continue with")
    o.add_argument(
        "--trust-pickle",
        action="store_true",
        help="let a --resume, --init-model or --load-replay file that needs unpickling load (it can run code)",
    )
    o.add_argument(
        "--init-model",
        default=None,
        help="start from the network of this model, e.g. one trained on another number of items (flags set the rest)",
    )
    o.add_argument(
        "--time-budget", type=non_negative_float, default=0, help="also stop after this many seconds of training (0: none)"
    )
    o.add_argument("--budget-clock", choices=("cpu", "wall"), default="cpu", help="what --time-budget counts (default: cpu)")
    o.add_argument("--save-replay", default=None, help="also write the final replay D here (.npz; see --load-replay)")
    o.add_argument("--tensorboard-log", default=None, help="tensorboard folder (default: runs/ with --wandb, else none)")
    o.add_argument("--log-interval", type=positive_int, default=1, help="dump logs every N iterations (default: 1)")
    o.add_argument("--wandb", action="store_true", help="log to Weights & Biases (docs/ecosystem.md)")
    o.add_argument("--wandb-project", default="sb3-r2", help="wandb project (default: sb3-r2)")
    o.add_argument("--wandb-entity", default=None, help="wandb entity (team or user; default: yours)")
    o.add_argument("--wandb-group", default=None, help="wandb group of runs")
    o.add_argument("--wandb-tags", nargs="+", default=[], metavar="TAG", help="wandb tags")
    o.add_argument("--wandb-name", default=None, help="wandb run name (default: wandb's)")
    v = p.add_argument_group("evaluation on a fixed test set (eval/mean_reward, eval/success_rate)")
    v.add_argument(
        "--eval-every",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="evaluate the network after every N iterations and at the end (default: 1 with --wandb, else 0: never)",
    )
    v.add_argument("--eval-instances", default=None, help="test set file (default: --eval-episodes generated instances)")
    v.add_argument("--eval-episodes", type=positive_int, default=20, help="generated test instances (default: 20)")
    v.add_argument("--eval-seed", type=int, default=12345, help="seed of the generated test set (default: 12345)")
    v.add_argument(
        "--eval-pictures", type=non_negative_int, default=4, help="packings logged as wandb.Image per evaluation (default: 4)"
    )
    o.add_argument("--progress-bar", action="store_true", help="show a progress bar")
    o.add_argument("--verbose", type=int, default=1, help="0 quiet, 1 logs (default: 1)")


def _flag(f: dataclasses.Field) -> str:
    return f.metadata.get("flag", "--" + f.name.replace("_", "-"))


def add_config_arguments(
    group: argparse._ActionsContainer, *, include: Sequence[str] | None = None, exclude: Sequence[str] = ()
) -> None:
    """One flag per :class:`~sb3_r2.r2zero.config.R2ZeroConfig` field (``include``, default all, less ``exclude``),
    in the fields' order, with the field's default, help and parser (:data:`~sb3_r2.experiments.argtypes.ARG_TYPES`)."""
    for f in config_fields():
        if (include is not None and f.name not in include) or f.name in exclude:
            continue
        kwargs: dict[str, Any] = {"default": f.default, "help": f.metadata["help"]}
        if "metavar" in f.metadata:
            kwargs["metavar"] = f.metadata["metavar"]
        if "action" in f.metadata:
            kwargs["action"] = f.metadata["action"]
        elif "choices" in f.metadata:
            kwargs["choices"] = f.metadata["choices"]
        else:
            kwargs["type"] = ARG_TYPES[f.metadata["type"]]
        group.add_argument(_flag(f), **kwargs)


def config_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`~sb3_r2.r2zero.config.R2ZeroConfig` values of parsed flags, by field name."""
    return {f.name: getattr(args, _flag(f)[2:].replace("-", "_")) for f in config_fields()}


class _StopOnSignal:
    """SIGINT and SIGTERM (while installed) ask training to stop at the next move; a second one raises
    ``KeyboardInterrupt`` at once, unless training is over (:attr:`saving`): then the second waits for the
    model to be written, and only a third raises.

    Stopping at a move rather than raising from the handler keeps the exception out of numba kernels (a
    ``KeyboardInterrupt`` raised inside one surfaces as a ``SystemError``) and lets the model be saved whole.
    Once a signal stopped the run, the ``sb3-r2`` process ignores both signals until it exits
    (:func:`~sb3_r2.common.interrupts.restore_handlers`).
    """

    SIGNALS = STOP_SIGNALS

    def __init__(self) -> None:
        self.received: int | None = None
        self.saving = False
        self.finished = False  # the run's files are complete: the sb3-r2 process then ignores the signals
        self._deferred = False
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is None:
            self.received = signum
        elif self.saving and not self._deferred:
            self._deferred = True
        else:
            raise KeyboardInterrupt

    def __enter__(self) -> _StopOnSignal:
        if threading.current_thread() is threading.main_thread():  # signal handlers can only be set there
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        # straight from this handler to the next one: no moment with Python's default handler in between
        restore_handlers(self._previous, stopped=self.received is not None, finished=self.finished and exc[0] is None)
        self._previous.clear()

    @property
    def exit_status(self) -> int:
        """``128 + signal number``, as a shell reports a process killed by it: 130 (SIGINT), 143 (SIGTERM)."""
        return 128 + int(self.received or signal.SIGINT)


def _stop_callback(stop: _StopOnSignal) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class StopOnSignal(BaseCallback):
        def _on_step(self) -> bool:
            return stop.received is None

    return StopOnSignal()


def _model_path(path: str) -> Path:
    """``path`` as ``model.save`` writes it: SB3 adds ``.zip`` to a name without a suffix."""
    p = Path(path)
    return p if p.suffix else p.with_name(p.name + ".zip")


def _npz_path(path: str) -> Path:
    """``path`` as a replay file is written: ``.npz`` added if missing (as :func:`numpy.savez` does)."""
    p = Path(path)
    return p if p.suffix == ".npz" else p.with_name(p.name + ".npz")


def _check_file(path: Path, flag: str, given: str) -> None:
    """``path`` (the file of ``flag given``) is not a folder, its folder can be written, and so can its name
    (one longer than the file system allows is refused here, not after training).

    :raises ValueError: one line saying why not.
    """
    if os.path.isdir(path):  # os.path does not raise, e.g. on a name too long to stat
        raise ValueError(f"{flag} {given} is a folder, not a file")
    check_writable_folder(path.parent)
    check_writable(path)


def _check_output(args: argparse.Namespace) -> tuple[Path, Path, Path | None]:
    """Check every output path before anything is trained; returns the model, checkpoint and replay paths
    (the checkpoint folder even with ``--checkpoint-every 0``: a run resumed from it removes it at the end).

    :raises ValueError: one line for the first path that cannot be written.
    """
    for flag, given in (("--save", args.save), ("--save-replay", args.save_replay), ("--checkpoint-dir", args.checkpoint_dir)):
        if given is not None and not given:
            raise ValueError(f"{flag}: the path is empty")
    save = _model_path(args.save)
    ckpt_dir = Path(args.checkpoint_dir) if args.checkpoint_dir else save.with_name(save.stem + ".ckpt")
    check_apart(args, save, ckpt_dir, _npz_path(args.save_replay) if args.save_replay else None)
    _check_file(save, "--save", args.save)
    if args.checkpoint_every:
        if os.path.lexists(ckpt_dir) and not os.path.isdir(ckpt_dir):
            raise ValueError(f"the checkpoint folder {ckpt_dir} is a file")
        if os.path.isdir(ckpt_dir):
            check_writable_folder(ckpt_dir)
        else:  # not made before training; its name is tried as a file's (e.g. one too long)
            check_writable_folder(ckpt_dir.parent)
            check_writable(ckpt_dir)
        resuming_it = args.resume is not None and Path(args.resume).resolve() == ckpt_dir.resolve()
        if TrainingCheckpoint(ckpt_dir).exists() and not resuming_it:
            raise ValueError(
                f"{ckpt_dir} holds the checkpoint of an unfinished run: continue it with --resume {ckpt_dir}, "
                "or remove it (or pass another --checkpoint-dir)"
            )
    replay = None
    if args.save_replay:
        replay = _npz_path(args.save_replay)
        _check_file(replay, "--save-replay", args.save_replay)
    if args.resume is not None and not os.path.exists(args.resume):
        raise ValueError(f"--resume {args.resume}: no such checkpoint folder or model file")
    if args.load_replay is not None:
        if args.resume is None or os.path.isdir(args.resume):
            raise ValueError("--load-replay goes with --resume MODEL.zip (a checkpoint folder holds its replay)")
        if not os.path.isfile(args.load_replay):
            raise ValueError(f"--load-replay {args.load_replay}: no such file")
    tb = args.tensorboard_log or ("runs" if args.wandb else None)
    if tb:
        check_writable_folder(tb)  # SB3 would make it only inside learn, after the env and model are built
    if args.wandb:
        check_writable_folder("models")  # WandbCallback's model_save_path, models/{run.id}
    if args.eval_instances is not None and not os.path.isfile(args.eval_instances):
        raise ValueError(f"--eval-instances {args.eval_instances}: no such file")
    return save, ckpt_dir, replay


def run(args: argparse.Namespace) -> int:
    if args.resume and args.init_model:
        raise ValueError("--resume and --init-model exclude each other: --resume continues a run, --init-model starts one")
    save, ckpt_dir, replay_path = _check_output(args)
    if args.workers:
        from sb3_r2.common.distributed import import_ray

        try:
            import_ray()
        except ImportError as e:  # one line (exit 2), not a traceback from inside learn()
            raise ValueError(str(e)) from None

    import sb3_r2  # noqa: F401
    from sb3_r2.common.callbacks import CLOCKS
    from sb3_r2.r2zero import R2Zero

    record: dict[str, Any] = {}
    record_path = None
    resume_ckpt = args.resume is not None and os.path.isdir(args.resume)
    if resume_ckpt:
        record_path = TrainingCheckpoint(args.resume).progress_path
        record = TrainingCheckpoint(args.resume).read()
        # the checkpoint's env wins, as its model's settings do
        env_, n_items, side = settings_from_record(record, args.env, record_path)
        args.env, args.n_items, args.side = env_, n_items or args.n_items, side or args.side
        family_from_record(record, args, record_path)
    args.env = args.env or DEFAULT_ENV
    family = None
    if args.generator != "cut" or args.edge_min is not None or args.edge_max is not None:
        # dim 3 checks the flags the most loosely (mixed: n_items <= side**dim); the env checks its own dimension
        family = family_from_args(args, 3, args.n_items, args.side)
    env = make_train_env(args.env, args.n_items, args.side, args.tsp_reward, family)
    tb = args.tensorboard_log
    callbacks: list[Any] = []
    run_ = None
    if args.wandb:
        import wandb
        from wandb.integration.sb3 import WandbCallback

        run_ = wandb.init(
            project=args.wandb_project,
            entity=args.wandb_entity,
            group=args.wandb_group,
            tags=args.wandb_tags or None,
            name=args.wandb_name,
            config=vars(args),
        )
        tb = tb or os.path.join("runs", run_.id)
        callbacks.append(wandb_logging(run_))
        # the model is saved there at the end of learn and uploaded with the run
        callbacks.append(WandbCallback(model_save_path=os.path.join("models", run_.id), verbose=args.verbose))
    every = args.eval_every if args.eval_every is not None else int(args.wandb)
    if every:
        callbacks.append(eval_callback(args, env, every, wandb_run=run_))
    spent = spent_from_record(record, CLOCKS, record_path)
    budget = None
    if args.time_budget:
        from sb3_r2.common.callbacks import StopTrainingOnTimeBudget

        budget = StopTrainingOnTimeBudget(
            args.time_budget, clock=args.budget_clock, spent=spent[args.budget_clock], verbose=args.verbose
        )
        callbacks.append(budget)
    load_kwargs = {
        "device": args.device,
        "tensorboard_log": tb,
        "verbose": args.verbose,
        "n_threads": args.threads,
        # hardware, like the threads: a resumed run uses this machine's workers
        "n_workers": args.workers,
        "ray_address": args.ray_address,
        "trust_pickle": args.trust_pickle,
    }
    if resume_ckpt:
        model, _ = TrainingCheckpoint(args.resume).load(R2Zero, env, **load_kwargs)
    elif args.resume:
        model = R2Zero.load(args.resume, env=env, **load_kwargs)
        if args.load_replay:
            model.load_replay_buffer(args.load_replay, trust_pickle=args.trust_pickle)
    else:
        warm = args.init_model is not None
        build = (
            functools.partial(R2Zero.warm_start, args.init_model, trust_pickle=args.trust_pickle)
            if warm
            else functools.partial(R2Zero, args.policy)
        )
        model = build(
            env,
            **config_from_args(args),
            policy_kwargs={"embed_dim": args.embed_dim, "n_layers": args.n_layers, "head_dim": args.head_dim},
            tensorboard_log=tb,
            verbose=args.verbose,
            seed=args.seed,
            device=args.device,
        )
    model.selfplay_rollout = selfplay_rollout_for(env)  # the algorithm knows no problem's heuristics
    checkpoint = TrainingCheckpoint(ckpt_dir)
    reserves = check_space(args, model, save, ckpt_dir, replay_path)
    t0 = {clock: f() for clock, f in CLOCKS.items()}

    def write_checkpoint(m: Any) -> None:
        now = {clock: spent[clock] + f() - t0[clock] for clock, f in CLOCKS.items()}
        extra = {"env": args.env, "n_items": args.n_items, "side": args.side, "total_timesteps": args.total_timesteps}
        extra |= family_record(family) if family is not None else {}
        checkpoint.write(m, {**extra, "cpu_s": now["cpu"], "wall_s": now["wall"]})

    if args.checkpoint_every:
        callbacks.append(IterationCheckpoint(write_checkpoint, every=args.checkpoint_every))
    # --total-timesteps is the run's total: a resumed run plays what is left, so it ends where the
    # uninterrupted one would
    todo = args.total_timesteps - (model.num_timesteps if args.resume else 0)
    full = None  # a write that found the disk full stopped training
    with _StopOnSignal() as stop:
        callbacks.append(_stop_callback(stop))
        try:
            if todo > 0:
                full = learn_or_disk_full(
                    model,
                    todo,
                    callback=callbacks,
                    log_interval=args.log_interval,
                    reset_num_timesteps=not args.resume,
                    progress_bar=args.progress_bar,
                )
            elif args.verbose:
                print(f"sb3-r2 train: the model has played {model.num_timesteps} moves already, nothing to train")
        except KeyboardInterrupt:
            stop.received = stop.received or signal.SIGINT
        except SystemError:
            # a second signal raised inside a numba kernel surfaces as "returned a result with an exception set"
            if stop.received is None:
                raise
        # from here a second signal waits for the files (and the handlers stay until the run returns): the
        # model is written whole, and the run ends with the one-line message and 130/143
        stop.saving = True
        if stop.received is not None:
            print(f"sb3-r2 train: interrupted ({signal.Signals(stop.received).name}), saving the model as it is")
        stopped_before_save = stop.received is not None
        if not stopped_before_save:
            calibrate_tsp_threshold(model, env, args.n_items, args.tsp_threshold)
        save_final(model, save, replay_path, reserves=reserves, full=full, checkpoint=checkpoint)
        late = stop.received is not None and not stopped_before_save  # it stopped nothing: the files it waited for are whole
        if late:
            print(late_signal_line("train", stop.received, save))
        status = (0 if stop.received is None or late else stop.exit_status) or int(full is not None)
        stop.finished = status == 0
        resumed_own = resume_ckpt and Path(args.resume).resolve() == ckpt_dir.resolve()
        if status == 0 and (args.checkpoint_every or resumed_own):
            checkpoint.remove()  # the run is complete: the model (and --save-replay) hold its final state
        elif status and checkpoint.exists():
            print(f"sb3-r2 train: continue exactly from the last completed iteration with --resume {checkpoint.folder}")
        print(f"trained {model.num_timesteps} moves in {time.perf_counter() - t0['wall']:.0f} s; wrote {save}")
        if run_ is not None:
            run_.finish()
    return status

"""Train an R2Zero model for one instance size within a time budget, warm-started from another size.

The paper trains one network per size. A set network takes any number of candidates, so here a model for
``n`` items starts from a model trained at another size (by default the shipped 10-item model) and
fine-tunes on ``n``-item instances for a stated budget of CPU (or wall-clock) seconds. ``sb3-r2 benchmark``
calls :func:`train_for_size` for every size that has no shipped model.

Nothing is lost on interruption: after every iteration the model, the replay ``D`` and the seconds spent
are checkpointed next to the target, and a new call resumes from there with what is left of the budget.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sb3_r2.common.callbacks import StopTrainingOnTimeBudget
from sb3_r2.common.files import write_json_atomic

__all__ = ["TrainingRecord", "train_for_size"]

TrainingRecord = dict[str, Any]


class _Checkpoint(BaseCallback):
    """After each iteration's update (at the next ``on_rollout_start``), write model, ``D`` and the budget spent."""

    def __init__(self, target: Path, budget: StopTrainingOnTimeBudget, record: TrainingRecord) -> None:
        super().__init__()
        self.target, self.budget, self.record = target, budget, record
        self._first = True
        self._wall0, self._t0 = float(record["wall_s"]), time.perf_counter()

    def _on_rollout_start(self) -> None:
        if self._first:  # nothing new since the start (or the checkpoint it resumed from)
            self._first = False
            return
        self.record["wall_s"] = self._wall0 + time.perf_counter() - self._t0
        write_checkpoint(self.model, self.target, self.record, self.budget.spent)

    def _on_step(self) -> bool:
        return True


def _paths(target: Path) -> tuple[Path, Path, Path]:
    """The checkpoint (model, replay ``D``) and the record of the model to be written at ``target``."""
    stem = target.with_suffix("")
    return Path(f"{stem}.partial.zip"), Path(f"{stem}.partial.replay.npz"), Path(f"{stem}.json")


def _write_record(model: Any, meta: Path, record: TrainingRecord, spent: float) -> TrainingRecord:
    full = {**record, "spent_s": spent, "moves": int(model.num_timesteps), "games": int(model._episode_num)}
    write_json_atomic(meta, full, indent=1)
    return full


def write_checkpoint(model: Any, target: Path, record: TrainingRecord, spent: float) -> None:
    """Write the checkpoint of the run that will produce ``target``, each file replaced whole (the model and
    the replay ``D`` are saved atomically, and neither is a pickle)."""
    partial, replay, meta = _paths(target)
    model.save(partial)
    model.save_replay_buffer(replay)
    _write_record(model, meta, record, spent)


def read_record(target: str | os.PathLike) -> TrainingRecord | None:
    """The record of a finished (or checkpointed) :func:`train_for_size` run, or ``None``."""
    meta = _paths(Path(target))[2]
    return json.loads(meta.read_text()) if meta.is_file() else None


def train_for_size(
    target: str | os.PathLike,
    *,
    dim: int,
    n_items: int,
    budget_s: float,
    init: str | os.PathLike | None = None,
    clock: str = "cpu",
    n_simulations: int = 32,
    side: int = 10,
    seed: int = 0,
    device: str = "cpu",
    verbose: int = 0,
    trust_pickle: bool = False,
) -> TrainingRecord:
    """Train (or resume, or skip when done) a model for ``dim``-D instances of ``n_items`` items.

    :param target: the model file to write (``.zip``); its record goes to the same name with ``.json``.
    :param dim: 2 or 3.
    :param n_items: items per training instance.
    :param budget_s: seconds of ``clock`` to train for, counted over every resumed run.
    :param init: model to start from (default: the shipped model for ``dim``); ``"none"`` trains from scratch.
    :param clock: ``"cpu"`` (process CPU seconds, default) or ``"wall"``.
    :param n_simulations: MCTS simulations per self-play move (the shipped models used 32; the paper 300).
    :param side: side of the square/cube the generator cuts.
    :param seed: seed of the run.
    :param device: torch device.
    :param verbose: 1 prints SB3's training log.
    :param trust_pickle: let ``init`` or the checkpoint load even if it needs unpickling (a file of an older
        version; unpickling can run code).
    :return: the record: settings, ``spent_s``, ``moves``, ``games``, ``wall_s`` and ``done``.
    """
    import gymnasium as gym
    import torch as th

    import sb3_r2  # noqa: F401  (registers the envs)
    from sb3_r2.r2zero.r2zero import R2Zero
    from sb3_r2.r2zero.solve import default_model_path

    target = Path(target)
    partial, replay, meta = _paths(target)
    record = read_record(target)
    if target.is_file() and record is not None and record.get("done"):
        return record
    if init is None:
        init = default_model_path(dim)
    init_s = "none" if str(init) == "none" else str(init)
    target.parent.mkdir(parents=True, exist_ok=True)
    env = gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=n_items, side=side)
    before = th.get_num_threads()
    th.set_num_threads(1)  # small batches: extra threads only contend
    try:
        spent = 0.0
        if partial.is_file() and record is not None:
            model = R2Zero.load(partial, env=env, device=device, verbose=verbose, trust_pickle=trust_pickle)
            if replay.is_file():
                model.load_replay_buffer(replay)
            spent = float(record.get("spent_s", 0.0))
            wall = float(record.get("wall_s", 0.0))
        else:
            settings = dict(n_simulations=n_simulations, seed=seed, verbose=verbose)
            model = (
                R2Zero("SetPolicy", env, device=device, **settings)
                if init_s == "none"
                else R2Zero.warm_start(init_s, env, device=device, trust_pickle=trust_pickle, **settings)
            )
            wall = 0.0
        record = {
            "dim": dim,
            "n_items": n_items,
            "side": side,
            "init": init_s,
            "budget_s": float(budget_s),
            "clock": clock,
            "n_simulations": int(model.n_simulations),
            "seed": seed,
            "done": False,
            "wall_s": wall,
        }
        budget = StopTrainingOnTimeBudget(budget_s, clock=clock, spent=spent)
        t0 = time.perf_counter()
        if spent < budget.seconds:
            # the move count is only an upper bound: the budget callback ends training
            model.learn(10**12, callback=[budget, _Checkpoint(target, budget, record)], reset_num_timesteps=spent == 0)
            spent = budget.spent
        record["wall_s"] = wall + time.perf_counter() - t0
        record["done"] = True
        model.save(target)
        done = _write_record(model, meta, record, spent)
        for p in (partial, replay):
            p.unlink(missing_ok=True)
    finally:
        th.set_num_threads(before)
        env.close()
    return done

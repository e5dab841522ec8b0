"""``python -m sb3_r2.zoo train|enjoy|record_video ...``: rl-baselines3-zoo's commands with ``r2zero`` and ``ppo_mask``.

Examples (logs under ``logs/``, as the zoo writes them)::

    python -m sb3_r2.zoo train --algo ppo_mask --env BinPack2D-v0 -n 20000
    python -m sb3_r2.zoo enjoy --algo ppo_mask --env BinPack2D-v0 -f logs -n 200
    python -m sb3_r2.zoo record_video --algo ppo_mask --env BinPack2D-v0 -f logs -n 100
    python -m sb3_r2.zoo train --algo r2zero --env BinPack2D-v0 -n 5000 -optimize --n-trials 20

Every flag is the zoo's (``python -m sb3_r2.zoo train --help``). Added to them: ``--conf-file`` defaults to this
package's file for ``r2zero`` and ``ppo_mask`` (:data:`HYPERPARAMS`); ``enjoy`` runs with ``--no-render``
(the bin-packing envs have no ``"human"`` render mode; ``record_video`` writes their ``rgb_array`` frames to an
mp4 under the run's ``videos/``); ``record_video`` builds its env with the hyperparameter file's ``env_kwargs``
as ``enjoy`` does; ``-optimize`` samples with :mod:`sb3_r2.zoo.hyperparams_opt`; and ``--vec-env subproc`` with
``r2zero`` stops at once with one line (R2Zero plays its games on one env in its own process).
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

__all__ = ["ALGOS", "HYPERPARAMS", "main", "register_algos"]

#: the hyperparameter files shipped for the algorithms this module adds, by zoo name
HYPERPARAMS: dict[str, Path] = {name: Path(__file__).parent / "hyperparams" / f"{name}.yml" for name in ("r2zero", "ppo_mask")}
#: the zoo names of the algorithms added to ``rl_zoo3.utils.ALGOS``: ``"module:class"``
ALGOS: dict[str, str] = {"r2zero": "sb3_r2.r2zero:R2Zero", "ppo_mask": "sb3_r2.zoo.algos:ObservationMaskedPPO"}
COMMANDS = ("train", "enjoy", "record_video")
PROG = "python -m sb3_r2.zoo"


def register_algos() -> dict[str, Any]:
    """Add :data:`ALGOS` to rl_zoo3's ``ALGOS`` (the dict its train, enjoy and experiment manager share) and return it.

    :raises ModuleNotFoundError: rl_zoo3 is not installed.
    """
    from rl_zoo3 import utils

    from sb3_r2.zoo.hyperparams_opt import register_samplers

    for name, target in ALGOS.items():
        module, cls = target.split(":")
        utils.ALGOS[name] = getattr(importlib.import_module(module), cls)
    register_samplers()
    return utils.ALGOS


def _has(argv: Sequence[str], *flags: str) -> bool:
    return any(a in flags or any(a.startswith(f + "=") for f in flags) for a in argv)


def _flag_values(argv: Sequence[str], *flags: str) -> list[str]:
    """The values given to ``flags`` (``-n 5``, ``--n-timesteps=5``)."""
    out = []
    for k, a in enumerate(argv):
        if a in flags and k + 1 < len(argv):
            out.append(argv[k + 1])
        out += [a.split("=", 1)[1] for f in flags if a.startswith(f + "=")]
    return out


def _check_counts(argv: Sequence[str]) -> str | None:
    """Why a count flag is bad (``-n -5`` would train or play nothing, silently), or ``None``."""
    for flag in ("-n", "--n-timesteps"):
        for v in _flag_values(argv, flag):
            try:
                ok = int(v) >= 1
            except ValueError:
                ok = False
            if not ok:
                return f"{flag} must be a positive integer, got {v!r}"
    return None


def _value(argv: Sequence[str], flag: str, default: str) -> str:
    for k, a in enumerate(argv):
        if a == flag and k + 1 < len(argv):
            return argv[k + 1]
        if a.startswith(flag + "="):
            return a.split("=", 1)[1]
    return default


def _algo(argv: Sequence[str]) -> str:
    return _value(argv, "--algo", "ppo")  # the zoo's default


@contextlib.contextmanager
def _record_video_env_kwargs() -> Iterator[None]:
    """The zoo's record_video, unlike its enjoy, builds the env without the hyperparameter file's ``env_kwargs``
    (saved in the run's ``config.yml``); a bin-packing env's action space depends on them, so they are added here."""
    from rl_zoo3 import utils

    create_test_env = utils.create_test_env

    def with_env_kwargs(env_id: str, *args: Any, hyperparams: dict[str, Any] | None = None, **kwargs: Any) -> Any:
        hyperparams = dict(hyperparams or {})
        kwargs["env_kwargs"] = {**hyperparams.pop("env_kwargs", {}), **(kwargs.get("env_kwargs") or {})}
        return create_test_env(env_id, *args, hyperparams=hyperparams, **kwargs)

    utils.create_test_env = with_env_kwargs
    try:
        yield
    finally:
        utils.create_test_env = create_test_env


@contextlib.contextmanager
def _zoo_run(argv: list[str]) -> Iterator[None]:
    """The zoo reads ``sys.argv``, and its train builds ``rl_zoo3.train.ExperimentManager``: both set for one call."""
    import rl_zoo3.train

    from sb3_r2.zoo.experiment import BinPackExperimentManager

    saved = sys.argv, rl_zoo3.train.ExperimentManager
    sys.argv, rl_zoo3.train.ExperimentManager = argv, BinPackExperimentManager
    try:
        yield
    finally:
        sys.argv, rl_zoo3.train.ExperimentManager = saved


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``train`` or ``enjoy`` of rl_zoo3 with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = f"usage: {PROG} {{{','.join(COMMANDS)}}} [rl_zoo3 flags ...]"
    if argv and argv[0] in ("-h", "--help"):
        print(f"{usage}\n\n{__doc__.split(chr(10))[0]}")
        return 0
    if not argv:
        print(f"{usage}\n{PROG}: error: give a command: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"{PROG}: error: unknown command {command!r}: use one of {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    if importlib.util.find_spec("rl_zoo3") is None:
        print(f'{PROG} {command}: error: rl_zoo3 is not installed: pip install "sb3-r2[zoo]"', file=sys.stderr)
        return 2
    bad = _check_counts(rest)
    if bad:
        print(f"{PROG} {command}: error: {bad}", file=sys.stderr)
        return 2
    import sb3_r2.envs  # noqa: F401  (registers BinPack2D-v0 and BinPack3D-v0 for the zoo's registry check)

    register_algos()
    algo = _algo(rest)
    if command == "train" and algo == "r2zero" and _value(rest, "--vec-env", "dummy") == "subproc":
        print(
            f"{PROG} train: error: --vec-env subproc does not work with r2zero: it plays its n_parallel_games games "
            "itself on one env in this process; drop --vec-env (and raise n_parallel_games for more games at once)",
            file=sys.stderr,
        )
        return 2
    if command == "train" and algo in HYPERPARAMS and not _has(rest, "-conf", "--conf-file"):
        rest += ["--conf-file", str(HYPERPARAMS[algo])]
    if command == "enjoy" and not _has(rest, "--no-render"):
        rest.append("--no-render")
    if command == "record_video":
        import runpy

        if importlib.util.find_spec("moviepy") is None:
            print(f'{PROG} record_video: error: moviepy is not installed: pip install "sb3-r2[video]"', file=sys.stderr)
            return 2

        # the zoo's record_video is a script (its work is under ``if __name__ == "__main__"``)
        with _zoo_run([f"{PROG} {command}", *rest]), _record_video_env_kwargs():
            runpy.run_module("rl_zoo3.record_video", run_name="__main__")
        return 0
    import gymnasium as gym
    from rl_zoo3.enjoy import enjoy
    from rl_zoo3.train import train

    try:
        with _zoo_run([f"{PROG} {command}", *rest]):
            (train if command == "train" else enjoy)()
    except (AssertionError, ValueError, FileNotFoundError, gym.error.Error) as e:
        # the zoo checks its input with assert (a missing log folder, an unknown env): its message, one line
        message = " ".join(str(e).split()) or type(e).__name__
        print(f"{PROG} {command}: error: {message[:300]}", file=sys.stderr)
        return 2
    return 0

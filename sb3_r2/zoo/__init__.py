"""rl-baselines3-zoo (``rl_zoo3``) for sb3-r2: ``python -m sb3_r2.zoo train|enjoy|record_video ...``.

It runs the zoo's own ``train``, ``enjoy`` and ``record_video`` (every flag of theirs works; ``train -optimize``
samples with :mod:`sb3_r2.zoo.hyperparams_opt`) with two algorithms added to its
``ALGOS``: ``r2zero`` (:class:`~sb3_r2.r2zero.R2Zero`) and ``ppo_mask`` (sb3-contrib's MaskablePPO, reading its
action mask from the observation, :class:`~sb3_r2.zoo.algos.ObservationMaskedPPO`), and with this package's
hyperparameter files (``hyperparams/r2zero.yml``, ``hyperparams/ppo_mask.yml``: ``BinPack2D-v0``,
``BinPack3D-v0``) as the default ``--conf-file``. Needs ``pip install "sb3-r2[zoo]"``; ``rl_zoo3`` is imported only
when a command runs, so this package imports without it.
"""

from __future__ import annotations

from sb3_r2.zoo.cli import ALGOS, HYPERPARAMS, main, register_algos

__all__ = ["ALGOS", "HYPERPARAMS", "main", "register_algos"]

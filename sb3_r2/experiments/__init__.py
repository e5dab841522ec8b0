"""The applications built on the library: the ``sb3-r2`` commands (:mod:`~sb3_r2.experiments.cli`), training
(:mod:`~sb3_r2.experiments.train`, :mod:`~sb3_r2.experiments.budgeted_training`), the benchmark, the threshold
ablation and the demo. Nothing in ``sb3_r2.r2zero``, ``sb3_r2.common`` or ``sb3_r2.baselines`` imports them."""

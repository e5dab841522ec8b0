"""Bin-packing environments of the R2 paper, installed as ``sb3_r2.envs``.

Importing this package (or :mod:`sb3_r2`) registers ``BinPack2D-v0`` and ``BinPack3D-v0``;
``gymnasium.make("sb3_r2:BinPack3D-v0")`` works with no prior import.
"""

from gymnasium.envs.registration import register, registry

from sb3_r2.envs.binpack import BinPack2DEnv, BinPack3DEnv, BinPackEnv, BinPackState, default_max_candidates
from sb3_r2.envs.generator import generate
from sb3_r2.envs.geometry import bin_cost, check_packing, ideal_cost, packing_reward
from sb3_r2.envs.instances import (
    InstanceFileError,
    InstanceSet,
    Solution,
    load_instances,
    load_solutions,
    save_instances,
    save_solutions,
)

__all__ = [
    "BinPack2DEnv",
    "BinPack3DEnv",
    "BinPackEnv",
    "BinPackState",
    "InstanceFileError",
    "InstanceSet",
    "Solution",
    "bin_cost",
    "check_packing",
    "default_max_candidates",
    "generate",
    "ideal_cost",
    "load_instances",
    "load_solutions",
    "packing_reward",
    "save_instances",
    "save_solutions",
]

for _id, _cls in (("BinPack2D-v0", "BinPack2DEnv"), ("BinPack3D-v0", "BinPack3DEnv")):
    if _id not in registry:
        register(id=_id, entry_point=f"sb3_r2.envs.binpack:{_cls}")

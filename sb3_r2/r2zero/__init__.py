"""R2Zero: Ranked Reward self-play with MCTS (R2 paper, Algorithm 1) and its set network (sec. 4.2)."""

from sb3_r2.r2zero.policies import MaskableSetPolicy, SetNetwork, SetPolicy
from sb3_r2.r2zero.r2zero import GameReplay, R2Zero

__all__ = ["GameReplay", "MaskableSetPolicy", "R2Zero", "SetNetwork", "SetPolicy"]

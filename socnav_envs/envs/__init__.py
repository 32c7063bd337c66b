"""Gymnasium envs of the family."""

from socnav_envs.envs.registered import (
    BlindCornerEnv,
    CircleCrossingEnv,
    DoorwayEnv,
    FrontalApproachEnv,
    GroupCrossingEnv,
    IntersectionEnv,
    LongMultiGoalEnv,
    NarrowCorridorEnv,
    OvertakingEnv,
    ParallelTrafficEnv,
    ReplayCrowdEnv,
    SquareCrossingEnv,
)
from socnav_envs.envs.socnav_env import SocNavEnv

__all__ = [
    "BlindCornerEnv",
    "CircleCrossingEnv",
    "DoorwayEnv",
    "FrontalApproachEnv",
    "GroupCrossingEnv",
    "IntersectionEnv",
    "LongMultiGoalEnv",
    "NarrowCorridorEnv",
    "OvertakingEnv",
    "ParallelTrafficEnv",
    "ReplayCrowdEnv",
    "SocNavEnv",
    "SquareCrossingEnv",
]
